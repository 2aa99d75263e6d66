"""The mask DB: one SQLite file holding every object's footprint (see :class:`MaskDB`)."""

from traypack.db.folder import export_folder, import_folder, read_folder
from traypack.db.store import DEFAULT_DB, MaskDB, ObjectRow, resolve_db_path

__all__ = ["DEFAULT_DB", "MaskDB", "ObjectRow", "resolve_db_path", "import_folder", "export_folder", "read_folder"]
