"""The fuzz suite: hypothesis draws bad values, files, plans and DBs for every command (tests/fuzz_cases.py) and
each must be refused the way the README promises: exit 2, exactly one ``error: ...`` line, no traceback, and the
sandbox (every file, the DB's content) unchanged; size cases also under 2 GB and 10 s.

The default run is sized for CI (about a minute on two cores). ``TRAYPACK_FUZZ_SCALE=10`` draws ten times as
many examples per class, with fresh randomness (the default run is derandomized: the same examples every run).
"""

from __future__ import annotations

import itertools
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz_cases import (
    EXPORT_TARGETS,
    STRATEGIES,
    USER_FILES,
    Case,
    Workspace,
    build_template,
    clone,
    export_target,
    run_case,
    run_inprocess,
    snapshot,
)

SCALE = float(os.environ.get("TRAYPACK_FUZZ_SCALE", "1"))
#: examples per class in the default run (each in-process example costs about 0.05-0.5 s, a size example ~2 s)
EXAMPLES = {"numbers": 60, "paths": 25, "text": 25, "plans": 50, "db": 40, "export": 12, "import": 8,
            "images": 15, "sizes": 8, "names": 20}


def fuzz_settings(cls: str) -> settings:
    return settings(max_examples=max(1, int(EXAMPLES[cls] * SCALE)), deadline=None, database=None,
                    derandomize=SCALE == 1, suppress_health_check=list(HealthCheck), print_blob=False)


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return build_template(tmp_path_factory.mktemp("fuzz") / "template")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    root = tmp_path_factory.mktemp("fuzzrun")
    counter = itertools.count()
    return lambda: root / f"ex{next(counter)}"


def check(case: Case, template: Workspace, scratch) -> None:  # type: ignore[no-untyped-def]
    o, probs = run_case(case, template, scratch())
    assert not probs, f"{case}: {'; '.join(probs)}\n argv: {o.argv}\n stderr: {o.stderr[-600:]}\n{o.traceback or ''}"


def _class_test(cls: str):  # type: ignore[no-untyped-def]
    @fuzz_settings(cls)
    @given(case=STRATEGIES[cls])
    def test(case: Case, template: Workspace, scratch) -> None:  # type: ignore[no-untyped-def]
        check(case, template, scratch)

    test.__name__ = f"test_fuzz_{cls}"
    test.__doc__ = f"Every drawn case of class {cls!r} is refused cleanly (see the module docstring)."
    return test


test_fuzz_numbers = _class_test("numbers")
test_fuzz_paths = _class_test("paths")
test_fuzz_text = _class_test("text")
test_fuzz_plans = _class_test("plans")
test_fuzz_db = _class_test("db")
test_fuzz_export = _class_test("export")
test_fuzz_import = _class_test("import")
test_fuzz_images = _class_test("images")
test_fuzz_sizes = _class_test("sizes")
test_fuzz_names = _class_test("names")


# -- no sequence of db commands deletes a file it did not create -------------------------------------------------
DB_STEP = st.one_of(
    st.tuples(st.just("export"), st.sampled_from(EXPORT_TARGETS), st.booleans()),
    st.tuples(st.just("import"), st.sampled_from(["ex", "ex/sub", "../ex2", ".", "masks"]), st.booleans()),
    st.tuples(st.just("rm"), st.sampled_from(["box_a", "disc_b", "nope"]), st.just(False)),
    st.tuples(st.just("add"), st.sampled_from(["box_a", "extra_1"]), st.booleans()),
    st.tuples(st.just("init"), st.just(""), st.just(False)),
    st.tuples(st.just("user file"), st.sampled_from(["ex", "ex/sub", "../ex2", "out"]), st.just(False)),
)


@settings(max_examples=max(1, int(12 * SCALE)), deadline=None, database=None, derandomize=SCALE == 1,
          suppress_health_check=list(HealthCheck))
@given(steps=st.lists(DB_STEP, min_size=2, max_size=7))
def test_db_command_sequences_delete_nothing_they_did_not_create(steps, template: Workspace, scratch) -> None:  # type: ignore[no-untyped-def]
    """Random sequences of db export (with and without --overwrite, into '.', '..', the DB's folder, folders
    where the user has put files, ...), import, add, rm and init: every file the user made is still there, as it
    was, after every step, and no step ends in a traceback."""
    ws = clone(template, scratch())
    try:
        users: dict[Path, bytes] = {ws.sandbox / rel: (ws.sandbox / rel).read_bytes() for rel in USER_FILES}
        users[ws.db] = b""  # the DB itself must survive too (its content may change)
        for i, (kind, arg, flag) in enumerate(steps):
            if kind == "user file":
                d = ws.work / arg
                d.mkdir(parents=True, exist_ok=True)
                f = d / f"mine_{i}.png"
                f.write_bytes(b"the user's picture")
                users[f] = f.read_bytes()
                continue
            if kind == "export":
                argv = ["db", "export", export_target(ws, arg), "--db", str(ws.db)] + (["--overwrite"] if flag else [])
            elif kind == "import":
                argv = ["db", "import", arg, "--db", str(ws.db)] + (["--replace"] if flag else [])
            elif kind == "rm":
                argv = ["db", "rm", arg, "--db", str(ws.db)]
            elif kind == "add":
                argv = ["db", "add", arg, "--mask", str(ws.mask), "--mm-per-px", "1", "--height-mm", "30",
                        "--db", str(ws.db)] + (["--replace"] if flag else [])
            else:
                argv = ["db", "init", "--db", str(ws.db)]
            o = run_inprocess(argv, ws.work)
            assert o.traceback is None, f"step {i} {argv}: {o.traceback}"
            assert o.code in (0, 2), f"step {i} {argv}: exit {o.code}: {o.stderr}"
            for f, data in users.items():
                assert f.exists(), f"step {i} {argv} deleted {f.relative_to(ws.sandbox)}"
                if f != ws.db:
                    assert f.read_bytes() == data, f"step {i} {argv} changed {f.relative_to(ws.sandbox)}"
    finally:
        shutil.rmtree(ws.sandbox, ignore_errors=True)


def test_workspace_is_valid(template: Workspace, scratch) -> None:  # type: ignore[no-untyped-def]
    """The base command lines the cases start from succeed (so a refusal is the bad input's doing)."""
    from tests.fuzz_cases import base_argv

    for cmd in ("pack", "db add", "report", "report compare", "report robustness", "replan", "localize", "marker",
                "collect"):
        ws = clone(template, scratch())
        try:
            before = snapshot(ws)
            o = run_inprocess(base_argv(cmd, ws), ws.work)
            assert o.traceback is None and o.code in (0, 1), f"{cmd}: exit {o.code}\n{o.stderr}\n{o.traceback}"
            assert snapshot(ws) != before, f"{cmd} wrote nothing"
        finally:
            shutil.rmtree(ws.sandbox, ignore_errors=True)
