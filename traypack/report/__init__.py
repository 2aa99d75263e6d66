"""Reports: pictures, tables and HTML pages of plans, and what happened on the real tray.

- :mod:`traypack.report.compare`: experiment I, the default strategy against the paper's baselines.
- :mod:`traypack.report.actual`: experiment II, a photo of the tray after placing -> shifts from the plan.
- :mod:`traypack.report.robustness`: Monte-Carlo placement error -> collision/overhang probability, safe gap.
- :mod:`traypack.report.feedback`: re-plan around the tray as it is observed (the paper's future work).
- :mod:`traypack.report.html`: one self-contained HTML page (images embedded) of all of the above.
"""
