"""The validation layer: every number, name, path, text file, JSON/YAML document and image that enters traypack
is checked here, before any work or allocation, and refused with one :class:`traypack.errors.BadInput` line.

- :mod:`traypack.inputs.numbers`: finite numbers in documented ranges (options, file fields).
- :mod:`traypack.inputs.names`: the one rule for object names (db add, import, objects files, export).
- :mod:`traypack.inputs.text`: text files (UTF-8 with or without BOM, bounded size).
- :mod:`traypack.inputs.documents`: JSON and YAML documents (bounded size and depth, finite numbers, no aliases).
- :mod:`traypack.inputs.paths`: output paths, and input files that must stay inside their folder.
- :mod:`traypack.inputs.images`: image files sized from their header before they are decoded.
- :mod:`traypack.inputs.sizing`: the limits of a request (grid cells, memory, objects) and their way out.
- :mod:`traypack.inputs.plan_schema`: the schema check of plan.json (and poses.json) documents.
"""
