"""`traypack db ...`: create, fill, inspect and export the mask DB."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from cli.common import DbOption, handles_bad_input
from traypack.db import MaskDB, export_folder, import_folder, read_folder, resolve_db_path
from traypack.db.store import check_footprint
from traypack.db.folder import prompt_from_name
from traypack.errors import BadInput
from traypack.footprint import Footprint, decode_mask_png
from traypack.inputs.images import read_mask_bytes
from traypack.inputs.names import check_name
from traypack.inputs.paths import check_output_file
from traypack.outputs import write_atomic

db_app = typer.Typer(help="The mask DB: one SQLite file of object footprints.", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(db_app, name="db")


@db_app.command("init")
@handles_bad_input
def init(db: DbOption = None) -> None:
    """Create an empty mask DB (or migrate an existing one to the current schema)."""
    path = resolve_db_path(db)
    existed = path.exists()
    with MaskDB.create(path) as m:
        typer.echo(f"{'opened' if existed else 'created'} {path} (schema v{m.schema_version}, {len(m)} objects)")


@db_app.command("add")
@handles_bad_input
def add(
    name: Annotated[str, typer.Argument(help="Unique object name, e.g. 025_mug.")],
    mask: Annotated[Path, typer.Option("--mask", help="PNG footprint: object white on black, top view.")],
    mm_per_px: Annotated[float, typer.Option("--mm-per-px", help="Scale of the mask, mm per pixel.")],
    height_mm: Annotated[float, typer.Option("--height-mm", help="Standing height of the object, mm.")],
    prompt: Annotated[str | None, typer.Option("--prompt", help="Text prompt / label. Default: from the name.")] = None,
    ycb_id: Annotated[str | None, typer.Option("--ycb-id", help="YCB id, if a YCB object.")] = None,
    replace: Annotated[bool, typer.Option("--replace", help="Replace an object of the same name.")] = False,
    db: DbOption = None,
) -> None:
    """Add one object from a PNG mask. The name: 1-100 letters, digits, _ - . +, starting with a letter or digit."""
    check_name(name, "object name")
    if not mask.is_file():
        raise BadInput(f"no mask file {mask}", "pass the PNG with --mask")
    m = decode_mask_png(read_mask_bytes(mask, "mask"), what=f"mask {mask}")
    fp = Footprint(name=name, mask=m, mm_per_px=mm_per_px, height_mm=height_mm, ycb_id=ycb_id,
                   prompt=prompt or prompt_from_name(name), provenance={"source_path": str(mask)})
    check_footprint(fp)
    with MaskDB.create(db) as d:
        row = d.add(fp, replace=replace)
    typer.echo(f"added {row.name}: {row.mask_width}x{row.mask_height} px at {row.mm_per_px} mm/px, "
               f"{row.area_mm2:.0f} mm², height {row.height_mm} mm")


@db_app.command("import")
@handles_bad_input
def import_(
    folder: Annotated[Path, typer.Argument(help="Folder of PNG masks with index.csv (e.g. ../shared/ycb/masks).")],
    replace: Annotated[bool, typer.Option("--replace", help="Replace objects that are already in the DB.")] = False,
    db: DbOption = None,
) -> None:
    """Import a folder of masks (all or nothing)."""
    items = read_folder(folder)  # every check before the DB is opened
    with MaskDB.create(db) as d:
        names = import_folder(d, items, replace=replace)
        typer.echo(f"imported {len(names)} objects into {d.path} ({len(d)} in all)")


@db_app.command("list")
@handles_bad_input
def list_(
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    db: DbOption = None,
) -> None:
    """List the objects in the DB."""
    with MaskDB.open(db) as d:
        rows = d.rows()
    if as_json:
        typer.echo(json.dumps([r.summary() for r in rows], indent=2))
        return
    head = f"{'name':<28} {'ycb_id':<22} {'height_mm':>9} {'mm/px':>6} {'size_px':>9} {'area_mm2':>9}  prompt"
    typer.echo(head)
    typer.echo("-" * len(head))
    for r in rows:
        typer.echo(f"{r.name:<28} {(r.ycb_id or '-'):<22} {r.height_mm:>9.1f} {r.mm_per_px:>6.3g} "
                   f"{f'{r.mask_width}x{r.mask_height}':>9} {r.area_mm2:>9.0f}  {r.prompt or ''}")
    typer.echo(f"{len(rows)} objects")


@db_app.command("show")
@handles_bad_input
def show(
    name: Annotated[str, typer.Argument(help="Object name.")],
    out: Annotated[Path | None, typer.Option("--out", help="Write the mask PNG here.")] = None,
    db: DbOption = None,
) -> None:
    """Show one object's metadata; optionally write its mask PNG."""
    if out is not None:
        check_output_file(out, "--out")
    with MaskDB.open(db) as d:
        row = d.row(name)
    fp = row.footprint()
    info = row.summary()
    w_mm, ang = fp.narrowest_width_mm()
    info["narrowest_width_mm"] = round(w_mm, 2)
    info["centroid_px"] = [round(c, 3) for c in fp.centroid_px]
    typer.echo(json.dumps(info, indent=2))
    if out is not None:
        write_atomic(out, row.mask_png)
        typer.echo(f"wrote {out}")


@db_app.command("export")
@handles_bad_input
def export(
    folder: Annotated[Path, typer.Argument(help="New or empty folder to write PNGs and index.csv into.")],
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an earlier export in FOLDER (only the unchanged files it wrote, listed in its .traypack-export).")] = False,
    db: DbOption = None,
) -> None:
    """Export every object to a folder that `db import` reads back losslessly (marked with .traypack-export)."""
    with MaskDB.open(db) as d:
        names = export_folder(d, folder, overwrite=overwrite)
    typer.echo(f"exported {len(names)} objects to {folder}")


@db_app.command("rename")
@handles_bad_input
def rename(
    old: Annotated[str, typer.Argument(help="Current object name.")],
    new: Annotated[str, typer.Argument(help="New name: 1-100 letters, digits, _ - . +, starting with a letter or digit.")],
    db: DbOption = None,
) -> None:
    """Rename one object (e.g. one whose name an older traypack accepted but the name rule does not)."""
    with MaskDB.open(db) as d:
        d.rename(old, new)
    typer.echo(f"renamed {old!r} to {new}")


@db_app.command("rm")
@handles_bad_input
def rm(name: Annotated[str, typer.Argument(help="Object name.")], db: DbOption = None) -> None:
    """Remove one object."""
    with MaskDB.open(db) as d:
        d.remove(name)
    typer.echo(f"removed {name}")
