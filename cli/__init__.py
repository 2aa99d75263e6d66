"""The `traypack` command line (Typer). Thin: parse, call the library, print."""
