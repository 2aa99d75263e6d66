"""One self-contained HTML page: every image is embedded as a base64 PNG data URI, no scripts, no external
resources, so the file opens offline in any browser and can be mailed as it is.

Build a :class:`Page`, add sections with the ``*_section`` helpers (each returns an HTML fragment), and write
``page.render()``. Images are RGB uint8 (H, W, 3) arrays.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from traypack.plan import Plan

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1800px}
h1{font-size:22px;margin:0 0 4px} h2{font-size:18px;border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
h3{font-size:15px;margin:18px 0 6px}
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f1f1f1}
td.l,th.l{text-align:left} tr.bad td{color:#b00020}
img{max-width:100%;height:auto;border:1px solid #ddd;margin:4px 0;display:block}
.note{color:#555;font-size:13px} .ok{color:#0a7d27} .warn{color:#b00020}
code{background:#f4f4f4;padding:0 3px}
"""


def png_data_uri(rgb: np.ndarray) -> str:
    """``data:image/png;base64,...`` of an RGB uint8 (H, W, 3) or grey (H, W) image."""
    a = np.asarray(rgb)
    bgr = cv2.cvtColor(a, cv2.COLOR_RGB2BGR) if a.ndim == 3 else a
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:  # pragma: no cover - only for empty arrays
        raise ValueError("cannot encode an empty image")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def esc(v: Any) -> str:
    """HTML-escaped text of ``v`` (None as an em dash)."""
    return "&mdash;" if v is None else html.escape(str(v))


def img(rgb: np.ndarray, alt: str) -> str:
    """An <img> with the picture embedded."""
    return f'<img alt="{esc(alt)}" src="{png_data_uri(rgb)}">'


def table(head: Sequence[str], rows: Iterable[Sequence[Any]], left: Sequence[int] = (0,),
          bad_rows: Sequence[int] = ()) -> str:
    """A <table>; columns in ``left`` are left-aligned, rows in ``bad_rows`` drawn in red."""
    lc = set(left)
    h = "".join(f'<th class="{"l" if i in lc else ""}">{esc(c)}</th>' for i, c in enumerate(head))
    body = []
    for n, r in enumerate(rows):
        cls = ' class="bad"' if n in set(bad_rows) else ""
        body.append(f"<tr{cls}>" + "".join(f'<td class="{"l" if i in lc else ""}">{esc(c)}</td>' for i, c in enumerate(r)) + "</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def _f(v: Any, nd: int = 1) -> str:
    return "" if v is None else f"{v:.{nd}f}"


@dataclass
class Page:
    """An HTML report page: a title, a subtitle and sections (title, HTML fragment)."""

    title: str
    subtitle: str = ""
    sections: list[tuple[str, str]] = field(default_factory=list)

    def add(self, title: str, body: str) -> None:
        self.sections.append((title, body))

    def render(self) -> str:
        """The whole page as HTML text (UTF-8)."""
        toc = "".join(f'<li><a href="#s{i}">{esc(t)}</a></li>' for i, (t, _) in enumerate(self.sections))
        secs = "".join(f'<h2 id="s{i}">{esc(t)}</h2>\n{b}\n' for i, (t, b) in enumerate(self.sections))
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{esc(self.title)}</title>"
                f"<style>{CSS}</style></head><body><h1>{esc(self.title)}</h1><p class=\"note\">{esc(self.subtitle)}</p>"
                f"<ul>{toc}</ul>\n{secs}</body></html>\n")


def plan_section(plan: Plan, picture: np.ndarray | None, name: str = "") -> str:
    """A plan: its picture, metrics (fill ratio, remaining usable space, largest free rectangle, used length),
    timing, and every object placed or not with the reason."""
    m = plan.metrics
    w, h = (m.get("largest_free_rect_mm") or [0, 0])[:2]
    ox, oy = (m.get("largest_free_rect_origin_mm") or [None, None])[:2]
    rows = [
        ("objects placed", f"{m.get('placed')} of {m.get('requested')}"),
        ("fill ratio (footprint area / tray area)", f"{100 * float(m.get('fill_ratio', 0)):.1f}%"),
        ("remaining usable space (largest free rectangle / tray area)", f"{100 * float(m.get('remaining_usable_ratio', 0)):.1f}%"),
        ("largest free rectangle", f"{w:g} x {h:g} mm" + (f" at ({ox:g}, {oy:g}) mm" if ox is not None else "")),
        ("used length along x", f"{float(m.get('used_length_mm', 0)):.0f} mm"),
    ]
    for k in ("collisions", "falls", "slots", "on_tray", "kept", "replanned"):
        if k in m:
            rows.append((k.replace("_", " "), str(m[k])))
    risk = m.get("risk")
    if risk:
        rows.append((f"risk at placement error {risk['sigma_mm']:g} mm / {risk['yaw_sigma_deg']:g}° (1-sigma)",
                     f"P(collision) {100 * risk['p_collision']:.1f}%, P(overhang) {100 * risk['p_overhang']:.1f}%, "
                     f"P(either) {100 * risk['p_either']:.1f}% (95% upper bound {100 * risk['p_either_upper95']:.1f}%, "
                     f"{risk['trials']} trials)"))
    keepouts = plan.tray.get("keepouts") or []
    if keepouts or plan.tray.get("calibration_sha256"):
        rows.append(("kept free (tray calibration " + str(plan.tray.get("calibration_sha256", ""))[:12] + ")",
                     ", ".join(str(k.get("label")) for k in keepouts) or "no marker on the floor"))
    timing = ", ".join(f"{k} {v:g}{'' if k == 'feasibility_queries' else ' ms'}" for k, v in plan.timing_ms.items())
    rows.append(("timing", timing or "—"))
    st = plan.settings or {}
    hand = st.get("hand")
    hand_name = hand.get("name") if isinstance(hand, dict) else "none"
    rows.append(("settings", (f"strategy {plan.strategy}, order {plan.order}, gap {st.get('gap_mm', '?')} mm, "
                              f"{st.get('rotations', '?')} yaws, hand {hand_name}")))
    out = [f"<h3>{esc(name)}</h3>" if name else ""]
    if picture is not None:
        out.append(img(picture, f"plan {name}"))
    out.append(table(("metric", "value"), rows, left=(0, 1)))
    pl_rows, bad = [], []
    per = {o.get("step"): o for o in (risk or {}).get("objects", [])}
    for i, p in enumerate(sorted(plan.placements, key=lambda p: (p.step is None, p.step or 0, p.name))):
        status = p.extra.get("status") or ("placed" if p.placed else "not placed")
        why = p.reason or ""
        if p.extra.get("why"):
            why = "; ".join(p.extra["why"]) + (f" — now: {p.reason}" if p.reason else "")
        if not p.placed:
            bad.append(i)
        row = [(p.step + 1) if p.step is not None else "", p.name, status, _f(p.x_mm), _f(p.y_mm), _f(p.yaw_deg),
               _f(p.height_mm, 0)]
        if risk:
            o = per.get(p.step) if p.placed else None
            row += ["" if o is None else f"{100 * o['p_collision']:.1f}%", "" if o is None else f"{100 * o['p_overhang']:.1f}%"]
        pl_rows.append((*row, why))
    head = ("step", "object", "status", "x mm", "y mm", "yaw °", "height mm")
    head += ("P(collision)", "P(overhang)") if risk else ()
    out.append(table((*head, "reason"), pl_rows, left=(1, 2, len(head)), bad_rows=bad))
    return "\n".join(out)


def compare_section(rows: Sequence[Mapping[str, Any]], picture: np.ndarray | None) -> str:
    """Experiment I: the table (objects stored, collisions/falls, remaining usable space) and the plans."""
    t = table(("method", "objects stored", "collisions", "falls", "remaining usable space", "largest free rectangle",
               "used length", "fill ratio", "time"),
              [(r["method"], f"{r['stored']} / {r['requested']}", r["collisions"], r["falls"],
                f"{100 * r['remaining_usable_ratio']:.1f}%",
                "{:g} x {:g} mm".format(*r["largest_free_rect_mm"]) if r.get("largest_free_rect_mm") else "",
                f"{r['used_length_mm']:.0f} mm", f"{100 * r['fill_ratio']:.1f}%", f"{r['time_ms']:.0f} ms") for r in rows])
    note = ('<p class="note">Remaining usable space: the largest empty axis-aligned rectangle of the tray floor over '
            'the tray area (for fixed-slots: the free slots only, the only space that method can use). Collisions '
            'and falls: objects the fixed-point deposition put onto an occupied slot or over the edge; the packing '
            'strategies never do that, they leave an object unplaced with its reason.</p>')
    return t + note + (img(picture, "experiment I plans side by side") if picture is not None else "")


def actual_section(res_json: Mapping[str, Any], picture: np.ndarray | None) -> str:
    """Experiment II: table 1 (shifts along x, y and Euclidean, cm), the average, figure 6, unmatched/extra."""
    rows = [(o["step"] + 1 if o["step"] is not None else "", o["name"], f"{o['dx_cm']:+.2f}", f"{o['dy_cm']:+.2f}",
             f"{o['distance_cm']:.2f}", f"{o['iou']:.2f}", "; ".join(o["notes"])) for o in res_json["objects"]]
    avg = res_json["average"]
    if avg["distance_cm"] is not None:
        rows.append(("", "average", f"{avg['dx_cm']:+.2f}", f"{avg['dy_cm']:+.2f}", f"{avg['distance_cm']:.2f}", "", ""))
    out = [table(("step", "object", "shift x cm", "shift y cm", "Euclidean cm", "IoU", "notes"), rows, left=(1, 6)),
           (f'<p class="note">Average Euclidean shift: <b>{_f(avg["distance_cm"], 2)} cm</b> over '
            f'{len(res_json["objects"])} matched objects (the paper\'s table 1 reports 1.65-2.82 cm per set). '
            f'Centroids measured on the {esc(res_json["object_plane"])} plane.</p>')]
    if res_json["not_found"]:
        out.append("<h3>Planned but not found</h3>" + table(("object", "planned at mm", "reason"),
                   [(m["name"], f"({_f(m['planned_mm'][0])}, {_f(m['planned_mm'][1])})", m["reason"]) for m in res_json["not_found"]],
                   left=(0, 2), bad_rows=list(range(len(res_json["not_found"])))))
    if res_json["extra"]:
        out.append("<h3>Found on the tray but not planned</h3>" + table(("blob", "centroid mm", "area mm²", "reason"),
                   [(e["blob"], f"({e['centroid_mm'][0]:.1f}, {e['centroid_mm'][1]:.1f})", f"{e['area_mm2']:.0f}", e["reason"])
                    for e in res_json["extra"]], left=(3,), bad_rows=list(range(len(res_json["extra"])))))
    for n in res_json.get("notes", []):
        out.append(f'<p class="note">{esc(n)}</p>')
    if picture is not None:
        out.append('<p class="note">Figure 6: plan with planned centroids (red), the actual tray rectified from the photo '
                   'with actual centroids (blue), and both overlaid (outlines: red planned, blue segmented).</p>')
        out.append(img(picture, "figure 6 overlay"))
    return "\n".join(out)


def robustness_section(rob_json: Mapping[str, Any]) -> str:
    """Monte-Carlo robustness: per-object and plan probabilities, and the safe-gap search."""
    r = rob_json
    head = (f'<p>Placement error: translation N(0, {r["sigma_mm"]:.2f} mm) along x and y (mean Euclidean shift '
            f'{r["mean_shift_mm"]:.1f} mm), yaw N(0, {r["yaw_sigma_deg"]:.2f}°), {r["trials"]} trials (seed {r["seed"]}). '
            f'P(some objects collide) = <b>{100 * r["p_collision"]:.1f}%</b>, P(some object overhangs the usable floor) = '
            f'<b>{100 * r["p_overhang"]:.1f}%</b>, P(either) = <b>{100 * r["p_fail"]:.1f}%</b> '
            f'(95% upper bound {100 * r["p_fail_upper95"]:.1f}%).</p>')
    t = table(("step", "object", "P(collision)", "P(overhang)", "P(either)"),
              [((o["step"] + 1) if o["step"] is not None else "", o["name"], f"{100 * o['p_collision']:.1f}%",
                f"{100 * o['p_overhang']:.1f}%", f"{100 * o['p_any']:.1f}%") for o in r["objects"]], left=(1,))
    out = [head, t]
    g = r.get("gap_search")
    if g:
        if g["gap_mm"] is not None:
            out.append(f'<p>Smallest gap with P(collision) &le; {100 * g["target"]:.0f}% (95% upper bound) at this error: '
                       f'<b>--gap-mm {g["gap_mm"]:g}</b> (plan: {g["base_gap_mm"]:g} mm); it costs '
                       f'<b>{g["cost_used_length_mm"]:+.0f} mm</b> of used length ({g["base_used_length_mm"]:.0f} -> '
                       f'{g["used_length_mm"]:.0f} mm), {g["placed"]} objects placed.</p>')
        else:
            out.append(f'<p class="warn">{esc(g["note"])}</p>')
        out.append(table(("gap mm", "placed", "used length mm", "P(collision)", "95% upper bound"),
                         [(f"{t['gap_mm']:g}", f"{t['placed']}/{t['requested']}", f"{t['used_length_mm']:.0f}",
                           f"{100 * t['p_collision']:.1f}%", f"{100 * t['p_collision_upper95']:.1f}%") for t in g["tries"]]))
        out.append('<p class="note">The gap separates objects from each other, not from the walls: the wall margin '
                   '(--margin-mm) is the lever for overhangs.</p>')
    return "\n".join(out)


def replan_section(rp_json: Mapping[str, Any], picture: np.ndarray | None) -> str:
    """Feedback: what was observed, which planned positions are no longer feasible and why, the new plan."""
    out = [f'<p>Observed on the tray: {len(rp_json["on_tray"])} planned object(s)'
           + (f', {len(rp_json["extra"])} unknown object(s)' if rp_json["extra"] else "")
           + f'. Kept as planned: {len(rp_json["kept"])}; re-planned: {len(rp_json["replanned"])}; '
           f'still unplaced: {len(rp_json["unplaced"])}.</p>']
    if rp_json["no_longer_feasible"]:
        out.append("<h3>Planned positions no longer feasible</h3>" + table(
            ("step", "object", "planned at", "why"),
            [((i["step"] + 1) if i["step"] is not None else "", i["name"],
              f"({i['planned']['x_mm']:.1f}, {i['planned']['y_mm']:.1f}) mm, {i['planned']['yaw_deg']:.0f}°",
              "; ".join(i["reasons"])) for i in rp_json["no_longer_feasible"]], left=(1, 3)))
    else:
        out.append('<p class="ok">Every planned position not yet used is still feasible.</p>')
    if picture is not None:
        out.append(img(picture, "re-planned tray"))
    return "\n".join(out)


def poses_section(poses: Mapping[str, Any], overlay: np.ndarray | None) -> str:
    """Localisation: verdict, reprojection error, and each object's pose in the robot (or camera) frame."""
    loc = poses.get("localization", {})
    out = [f'<p>Tray found: verdict <b>{esc(loc.get("verdict"))}</b>, reprojection error '
           f'{_f(loc.get("reprojection_error_px"), 3)} px, expected tray-corner error '
           f'{_f(loc.get("expected_corner_error_mm"), 2)} mm; poses in frame <code>{esc(poses.get("frame_id"))}</code>.'
           + (f' {esc(poses["frame_note"])}.' if poses.get("frame_note") else "") + "</p>"]
    rows = []
    for o in poses.get("objects", []):
        pp = o["object_pose"]["pose"]["position"]
        q = o["object_pose"]["pose"]["orientation"]
        hp = o["hand_pose"]["pose"]["position"]
        rows.append(((o["step"] + 1) if o["step"] is not None else "", o["name"],
                     f"({pp['x']:.4f}, {pp['y']:.4f}, {pp['z']:.4f})", f"({q['x']:.3f}, {q['y']:.3f}, {q['z']:.3f}, {q['w']:.3f})",
                     f"({hp['x']:.4f}, {hp['y']:.4f}, {hp['z']:.4f})"))
    out.append(table(("step", "object", "object position m", "orientation xyzw", "hand position m"), rows, left=(1,)))
    if overlay is not None:
        out.append(img(overlay, "localisation overlay"))
    return "\n".join(out)
