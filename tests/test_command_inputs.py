"""Bad input and bad output paths through every command but ``run`` (issue 30, items 1 and 5):
``warpgran plot | snapshot | info | bench --json | pareto --json | stability --out`` and the
config checks they share (deep nesting, overlong values, a huge sweep, the tray drag bound).

Every case runs ``warpgran.tools.cli.main`` in this process (argv and all) and must:

* exit with code 2 (a user mistake, docs/output.md),
* print exactly one line ``warpgran <command>: error: ...`` on stderr that names the offending
  file or option (``needle``), and no traceback,
* leave every file as it found it: the tiny result, its config and trajectory, and each case's
  own files are compared byte for byte and by mtime before and after; nothing is created.

One tiny ensemble (a fixed pair at two gaps, L = 8, one transient and one measured cycle, two
realisations, frames of realisation 0) is run once for the module on the CPU, as in
tests/test_cli.py; every case stops before any simulation, so the module takes seconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import logging
import os
import shutil
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran.config.limits import MAX_NESTING, MAX_SWEEP_POINTS, TRAY_DRAG_MARGIN, max_tray_drag
from warpgran.config.loading import load_config
from warpgran.config.sections import OMEGA, ConfigError
from warpgran.ensemble.checkpoint import save_arrays
from warpgran.tools import cli
from conftest import tiny_toml

TINY = tiny_toml(cycles=1, realisations=2, batch=None, extra="[trajectory]\nevery = 1\n")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """The module's tiny run: its folder with ``tiny.toml``, ``r.h5`` and the frames ``r.h5.p0000.r000000.gsd``."""
    d = tmp_path_factory.mktemp("inputs")
    (d / "tiny.toml").write_text(TINY)
    with contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(["run", str(d / "tiny.toml"), "--out", str(d / "r.h5"), "--quiet"])
    logging.getLogger("warpgran").handlers[:] = []  # the run's handler holds the captured stream
    assert code == 0
    return d


# ------------------------------------------------------------------ the files a case may use


def _make(kind: str, d: Path, made: Path) -> Path:
    """A file of ``kind`` in the case's folder ``d``."""
    p = d / {"config": "c.toml", "gsd": "f.gsd", "result": "r.h5"}.get(kind, f"{kind}.h5")
    if kind == "missing":
        return d / "missing.h5"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "truncated":  # the first 4 KiB of a real result: the superblock, no tree
        p.write_bytes((made / "r.h5").read_bytes()[:4096])
    elif kind == "text":
        p.write_text("this is not a result\n")
    elif kind == "foreign":  # HDF5 of another program
        with h5py.File(p, "w") as f:
            f["data"] = np.arange(3)
    elif kind == "checkpoint":  # a file of <result>.run/, as the run writes it
        save_arrays(p, {"x": np.zeros(3)}, {"cycles_done": 1})
    elif kind == "directory":
        p.mkdir()
    elif kind == "dangling":
        p.symlink_to(d / "nowhere.h5")
    elif kind in ("result", "config", "gsd"):
        shutil.copy(made / {"result": "r.h5", "config": "tiny.toml", "gsd": "r.h5.p0000.r000000.gsd"}[kind], p)
    else:
        raise ValueError(kind)
    return p


def _state(*folders: Path) -> dict:
    """Every entry under ``folders``: (kind, sha256, mtime_ns) by path; links not followed."""
    out = {}
    for folder in folders:
        for p in sorted(folder.rglob("*")):
            st = os.lstat(p)
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink() else None
            out[p] = (st.st_mode & 0o170000, digest, st.st_mtime_ns)
    return out


def _fails_cleanly(argv: list[str], needle: str, capsys, *folders: Path) -> str:
    """Run ``warpgran ARGV``; assert exit code 2, one stderr line naming ``needle``, no traceback
    and no file created, changed or lost under ``folders``. Returns the line."""
    before = _state(*folders)
    capsys.readouterr()
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse's one-line error (arguments.OneLineParser)
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warpgran {argv[0]}: error: "), err
    assert "Traceback" not in err and needle in lines[0], err
    assert _state(*folders) == before
    assert Path("/dev/null").is_char_device()
    return lines[0]


# ------------------------------------------------------------------ inputs of plot, snapshot, info

BAD_INPUTS = {
    "missing": "no such file",
    "empty": "is empty",
    "truncated": "damaged or truncated",
    "text": "is a text file",
    "foreign": "another program",
    "checkpoint": "checkpoint",
    "directory": "is a directory",
    "dangling": "link to nothing",
}
INPUT_COMMANDS = {"plot": [], "snapshot": ["--out", "{d}/s.png"], "info": []}


@pytest.mark.parametrize("kind", sorted(BAD_INPUTS))
@pytest.mark.parametrize("command", sorted(INPUT_COMMANDS))
def test_a_bad_input_file_is_one_line(command, kind, made, tmp_path, capsys):
    path = _make(kind, tmp_path, made)
    extra = [a.format(d=tmp_path) for a in INPUT_COMMANDS[command]]
    line = _fails_cleanly([command, str(path)] + extra, BAD_INPUTS[kind], capsys, made, tmp_path)
    assert str(path) in line  # names the file


@pytest.mark.parametrize("command, kind, needle", [
    ("plot", "gsd", "is a GSD trajectory, expected a warpgran result"),  # a trajectory where a result is expected
    ("plot", "config", "is a text file, expected a warpgran result"),
    ("info", "gsd", "is a GSD trajectory"),
])
def test_an_input_of_another_kind_is_one_line(command, kind, needle, made, tmp_path, capsys):
    _fails_cleanly([command, str(_make(kind, tmp_path, made))], needle, capsys, made, tmp_path)


def test_a_result_named_as_a_config_is_refused_by_its_content(made, tmp_path, capsys):
    cfg = tmp_path / "looks.toml"
    shutil.copy(made / "r.h5", cfg)
    _fails_cleanly(["info", str(cfg)], "is an HDF5 file, expected a config", capsys, made, tmp_path)


def test_a_result_under_another_name_is_read_as_a_result(made, tmp_path, capsys):
    # the kind comes from the content where the name does not say it: --point is checked against
    # the result's two points, as for r.h5
    odd = tmp_path / "r.dat"
    shutil.copy(made / "r.h5", odd)
    _fails_cleanly(["info", str(odd), "--point", "2"], "--point 2: the result (sweep points) has 2", capsys, made,
                   tmp_path)
    assert cli.main(["info", str(odd), "--point", "1"]) == 0


def test_a_device_as_input_is_refused_without_reading_it(made, tmp_path, capsys):
    _fails_cleanly(["plot", "/dev/zero"], "not a regular file", capsys, made, tmp_path)


def test_a_fifo_as_input_is_refused_without_opening_it(made, tmp_path, capsys):
    fifo = tmp_path / "pipe.h5"
    os.mkfifo(fifo)  # opening it for reading would block until a writer comes
    _fails_cleanly(["snapshot", str(fifo), "--out", str(tmp_path / "s.png")], "not a regular file", capsys, made,
                   tmp_path)


@pytest.mark.parametrize("content, needle", [
    (b"", "is empty"),
    (b"frames\n", "is a text file, expected a GSD trajectory"),
    (None, "damaged or truncated"),  # the first 256 bytes of a real trajectory: its header, no index
])
def test_a_bad_trajectory_is_one_line(content, needle, made, tmp_path, capsys):
    gsd = tmp_path / "f.gsd"
    gsd.write_bytes((made / "r.h5.p0000.r000000.gsd").read_bytes()[:256] if content is None else content)
    _fails_cleanly(["snapshot", str(gsd), "--out", str(tmp_path / "s.png")], needle, capsys, made, tmp_path)


def test_a_line_break_in_a_file_name_keeps_the_error_one_line(made, tmp_path, capsys):
    line = _fails_cleanly(["plot", str(tmp_path / "a\nb.h5")], "no such file", capsys, made, tmp_path)
    assert "a\\nb.h5" in line


def test_plot_checks_every_result_before_any_figure(made, tmp_path, capsys):
    _fails_cleanly(["plot", str(made / "r.h5"), str(_make("checkpoint", tmp_path, made)), "--out", str(tmp_path)],
                   "checkpoint", capsys, made, tmp_path)


# ------------------------------------------------------------------ indices and counts

INDEX_CASES = [
    # (argv after the command, needle); {r} the result, {g} the trajectory, {c} the config, {d} the case folder
    (["snapshot", "{r}", "--point", "2", "--out", "{d}/s.png"], "--point 2"),  # two sweep points: 0 and 1
    (["snapshot", "{r}", "--point", "-1", "--out", "{d}/s.png"], "--point -1"),
    (["snapshot", "{r}", "--realisation", "2", "--out", "{d}/s.png"], "--realisation 2"),  # R = 2
    (["snapshot", "{r}", "--realisation", "-1", "--out", "{d}/s.png"], "--realisation -1"),
    (["snapshot", "{r}", "--cycles", "-1", "--out", "{d}/s.png"], "--cycles -1"),
    (["snapshot", "{r}", "--cycles", str(10**18), "--out", "{d}/s.png"], "--cycles"),  # past 2^53 steps
    (["snapshot", "{g}", "--frame", "99", "--out", "{d}/s.png"], "--frame 99"),
    (["snapshot", "{g}", "--frame", "-99", "--out", "{d}/s.png"], "--frame -99"),
    (["snapshot", "{g}", "--movie", "--out", "{d}/s.gif"], "--movie"),
    (["snapshot", "{r}", "--movie", "--fps", "0", "--out", "{d}/m.gif"], "--fps 0"),
    (["snapshot", "{r}", "--movie", "--fps", "1000", "--out", "{d}/m.gif"], "--fps 1000"),  # delays of 1/100 s
    (["snapshot", "{r}", "--movie", "--frames-per-cycle", "0", "--out", "{d}/m.gif"], "--frames-per-cycle 0"),
    (["snapshot", "{r}", "--movie", "--movie-cycles", "0", "--out", "{d}/m.gif"], "--movie-cycles 0"),
    (["snapshot", "{r}", "--movie", "--movie-cycles", str(10**9), "--out", "{d}/m.gif"], "--movie-cycles"),
    (["info", "{r}", "--point", "7"], "--point 7"),
    (["info", "{c}", "--point", "9"], "--point 9"),
]


@pytest.mark.parametrize("argv, needle", INDEX_CASES, ids=[" ".join(a[2:4]) for a, _ in INDEX_CASES])
def test_an_index_or_count_out_of_range_is_one_line(argv, needle, made, tmp_path, capsys):
    sub = {"r": made / "r.h5", "g": made / "r.h5.p0000.r000000.gsd", "c": made / "tiny.toml", "d": tmp_path}
    line = _fails_cleanly([a.format(**sub) for a in argv], needle, capsys, made, tmp_path)
    assert "expected" in line  # says what is allowed


# ------------------------------------------------------------------ outputs

#: (command argv before the target, the option naming the target, the file name a valid target would have)
OUTPUT_COMMANDS = {
    "snapshot": (["snapshot", "{r}", "--out"], "--out", "s.png"),
    "bench": (["bench", "--device", "cpu", "--json"], "--json", "b.json"),
    "pareto": (["pareto", "--device", "cpu", "--json"], "--json", "p.json"),
    "stability": (["stability", "--out"], "--out", "m.json"),
}
TARGETS = {  # what the target is -> the words of the refusal
    "the input result": "",
    "a config": "expected a file name ending in",  # c.toml: the wrong ending is the reason said first
    "a directory": "is a directory",
    "/dev/null": "not a regular file",
    "an unrelated file": "is not",
    "a dangling link": "link to nothing",
}


def _target(what: str, d: Path, made: Path, name: str) -> str:
    if what == "the input result":
        return str(made / "r.h5")
    if what == "a config":
        return str(_make("config", d, made))
    if what == "a directory":
        (d / name).mkdir()
        return str(d / name)
    if what == "/dev/null":
        return "/dev/null"
    if what == "an unrelated file":  # named as the command's own kind would be, but not its
        (d / name).write_bytes(b"\x89PNG\r\n\x1a\n not ours" if name.endswith(".png") else b'{"rows": []}')
        return str(d / name)
    (d / name).symlink_to(d / "nowhere")
    return str(d / name)


@pytest.mark.parametrize("what", sorted(TARGETS))
@pytest.mark.parametrize("command", sorted(OUTPUT_COMMANDS))
def test_an_output_never_replaces_what_is_not_its_own(command, what, made, tmp_path, capsys):
    head, option, name = OUTPUT_COMMANDS[command]
    target = _target(what, tmp_path, made, name)
    argv = [a.format(r=made / "r.h5") for a in head] + [target]
    line = _fails_cleanly(argv, TARGETS[what], capsys, made, tmp_path)
    assert option in line and target in line


@pytest.mark.parametrize("what, needle", [("a file", "is not a directory"), ("/dev/null", "is not a directory"),
                                          ("a dangling link", "link to nothing")])
def test_plot_out_must_be_a_directory(what, needle, made, tmp_path, capsys):
    out = "/dev/null" if what == "/dev/null" else str(tmp_path / "figs")
    if what == "a file":
        Path(out).write_text("mine\n")
    elif what == "a dangling link":
        Path(out).symlink_to(tmp_path / "nowhere")
    _fails_cleanly(["plot", str(made / "r.h5"), "--out", out], needle, capsys, made, tmp_path)


def test_plot_never_replaces_a_foreign_file_among_its_figures(made, tmp_path, capsys):
    (tmp_path / "fig6_forces.png").write_bytes(b"\x89PNG\r\n\x1a\n someone's figure")
    _fails_cleanly(["plot", str(made / "r.h5"), "--out", str(tmp_path)], "fig6_forces.png", capsys, made, tmp_path)


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--device", "cpu", "--json", "{d}/x.json"], "--json"),  # pareto's record is not bench's
    (["stability", "--out", "{d}/m.json", "--figure", "{d}/c.toml"], "--figure"),
    (["pareto", "--device", "cpu", "--plot", "{d}/c.toml"], "--plot"),
])
def test_a_record_or_figure_of_another_kind_is_not_replaced(argv, needle, made, tmp_path, capsys):
    (tmp_path / "x.json").write_text('{"creator": "warpgran pareto", "rows": []}')
    _make("config", tmp_path, made)
    _fails_cleanly([a.format(d=tmp_path) for a in argv], needle, capsys, made, tmp_path)


@pytest.mark.parametrize("argv, needle", [
    (["snapshot", "{r}", "--out", ""], "--out ''"),  # empty: an error, not the default name
    (["plot", "{r}", "--out", ""], "--out ''"),
    (["snapshot", "{r}", "--out", "{d}/s.jpg"], "ending in .png"),
    (["snapshot", "{r}", "--device", "bogus", "--out", "{d}/s.png"], "--device bogus"),
    (["snapshot", "{r}", "--device", "cuda:99", "--out", "{d}/s.png"], "--device cuda:99"),  # no host has 100
])
def test_an_empty_or_misnamed_out_or_an_unknown_device_is_one_line(argv, needle, made, tmp_path, capsys):
    _fails_cleanly([a.format(r=made / "r.h5", d=tmp_path) for a in argv], needle, capsys, made, tmp_path)


def test_json_into_a_new_folder_is_written_whole(tmp_path):
    from warpgran.ensemble.paths import is_warpgran_json, write_text

    p = write_text(tmp_path / "new" / "deeper" / "b.json", '{"creator": "warpgran bench"}')
    assert is_warpgran_json(p, "bench") and [q.name for q in p.parent.iterdir()] == ["b.json"]


def test_snapshot_out_never_replaces_the_trajectory(made, tmp_path, capsys):
    gsd = _make("gsd", tmp_path, made)
    _fails_cleanly(["snapshot", str(made / "r.h5"), "--out", str(gsd)], str(gsd), capsys, made, tmp_path)


def test_snapshot_replaces_its_own_png_and_gif_atomically(made, tmp_path, capsys):
    # the other side of the policy: a file the command wrote is its own kind and is replaced
    png, gif = tmp_path / "s.png", tmp_path / "m.gif"
    for _ in range(2):
        assert cli.main(["snapshot", str(made / "r.h5"), "--cycles", "0", "--out", str(png)]) == 0
        assert cli.main(["snapshot", str(made / "r.h5"), "--cycles", "0", "--movie", "--movie-cycles", "1",
                         "--frames-per-cycle", "2", "--out", str(gif)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.gif", "s.png"]  # no temporary left


ROOT = Path(__file__).resolve().parents[1]


def test_every_committed_record_is_its_own_tools_and_no_others():
    # the records in docs/ (written before records had a "creator") stay replaceable by a rerun of
    # their own tool, and by no other tool
    from warpgran.ensemble.paths import is_warpgran_json

    tools = ("bench", "pareto", "stability")
    records = {t: sorted(p for p in (ROOT / "docs").rglob(f"{t}*.json")) for t in tools}
    assert all(records.values())
    for tool, paths in records.items():
        for p in paths:
            assert [t for t in tools if is_warpgran_json(p, t)] == [tool], p


def test_an_untagged_figure_is_its_tools_only_beside_its_record(tmp_path):
    # docs/stability.png was drawn before figures were tagged: beside its own record (same stem)
    # a rerun may replace it; alone, or beside another tool's record, it is anybody's figure
    from warpgran.ensemble.output_files import OutputPathError
    from warpgran.ensemble.paths import check_output

    png, record = tmp_path / "stability.png", tmp_path / "stability.json"
    shutil.copy(ROOT / "docs" / "stability.png", png)
    with pytest.raises(OutputPathError, match="is not a PNG figure of warpgran"):
        check_output(png, "png", record=(record, "stability"))  # no record there yet
    shutil.copy(ROOT / "docs" / "stability.json", record)
    assert check_output(png, "png", record=(record, "stability")) == png
    with pytest.raises(OutputPathError, match="is not a PNG figure of warpgran"):
        check_output(png, "png", record=(record, "pareto"))
    with pytest.raises(OutputPathError, match="is not a PNG figure of warpgran"):
        check_output(png, "png")


def test_plot_replaces_its_own_figures(made, tmp_path, capsys):
    for _ in range(2):  # the second run finds the first's PNG, PDF and CSV files: its own, replaced
        assert cli.main(["plot", str(made / "r.h5"), "--out", str(tmp_path)]) == 0
    names = [p.name for p in tmp_path.iterdir()]
    assert "fig6_forces.pdf" in names and not [n for n in names if ".tmp" in n]


def test_stability_default_output_is_in_the_working_directory(made, tmp_path, capsys, monkeypatch):
    # stability_<scheme>.json of the working directory, never docs/: checked (and refused here,
    # a foreign file) before any point of the map runs
    monkeypatch.chdir(tmp_path)
    (tmp_path / "stability_paper.json").write_text("{}")
    _fails_cleanly(["stability", "--scheme", "paper"], "stability_paper.json", capsys, made, tmp_path)
    assert not (tmp_path / "docs").exists()


# ------------------------------------------------------------------ config text


def _config_case(text: str, d: Path) -> str:
    p = d / "bad.toml"
    p.write_text(text)
    return str(p)


def test_deep_nesting_is_one_line_not_a_recursion_error(made, tmp_path, capsys):
    text = "[drive]\nA0 = " + "[" * 100_000 + "]" * 100_000 + "\n"  # past Python's recursion limit
    _fails_cleanly(["info", _config_case(text, tmp_path)], f"nested deeper than {MAX_NESTING}", capsys, made, tmp_path)


def test_nesting_just_past_the_bound_is_refused_and_at_it_read(tmp_path):
    # the levels are the root table, [drive] and the arrays: MAX_NESTING - 2 arrays are read (and the
    # value then refused as no number), one more is refused as nesting
    ok = "[drive]\nA0 = " + "[" * (MAX_NESTING - 2) + "]" * (MAX_NESTING - 2) + "\n"
    with pytest.raises(ConfigError, match="drive.A0"):
        load_config(ok)
    with pytest.raises(ConfigError, match="nested deeper"):
        load_config("[drive]\nA0 = " + "[" * (MAX_NESTING - 1) + "]" * (MAX_NESTING - 1) + "\n")


@pytest.mark.parametrize("text, needle", [
    ('[inclusions]\nmode = "' + "x" * 10_000 + '"\n', "inclusions.mode"),
    ("[drive]\nA0 = [" + ", ".join(["1.0"] * 10_000) + "]\n", "drive.A0"),
    ("[drive]\n" + "a" * 10_000 + " = 1.0\n", "unknown key"),
    ("[run]\nseed = " + "9" * 5_000 + "\n", "number too long"),  # past Python's 4300 digits
])
def test_an_overlong_value_is_cut_in_the_error_line(text, needle, made, tmp_path, capsys):
    line = _fails_cleanly(["info", _config_case(text, tmp_path)], needle, capsys, made, tmp_path)
    # the echo is cut at limits.ECHO_MAX = 80 characters; the rest of the line (key, range, path) is
    # at most a few hundred, far below the 10^4 characters of the value
    assert "..." in line and len(line) < 400


def test_a_huge_sweep_is_refused_before_it_is_expanded(made, tmp_path, capsys):
    n = 1000  # 1000^3 = 1e9 points, 1e5 times the bound: expanding them would take days
    values = "[" + ", ".join(f"{0.5 + 1e-4 * i:.4f}" for i in range(n)) + "]"
    text = f'[sweep]\n"grains.phi" = {values}\n"drive.A0" = {values}\n"box.L" = [{", ".join(str(10 + i) for i in range(n))}]\n'
    t0 = time.perf_counter()
    line = _fails_cleanly(["info", _config_case(text, tmp_path)], "[sweep]", capsys, made, tmp_path)
    assert f"at most {MAX_SWEEP_POINTS}" in line
    assert time.perf_counter() - t0 < 10.0  # parsing the 3000 values; validating 1e9 points would be ~1e5 s


# ------------------------------------------------------------------ the tray drag bound


FIXED = ["box.L=8.0", "grains.phi=0.5", "inclusions.mode=fixed", "inclusions.d=0.5", "run.dt=5e-4",
         "run.transient_cycles=0", "run.cycles=1", "run.realisations=1", "run.device=cpu"]


def _drag_bound(cfg) -> float:
    return max_tray_drag(cfg.contact.k, cfg.contact.max_overlap, cfg.grains.polydispersity,
                         cfg.inclusions.diameter) / (cfg.drive.A0 * OMEGA)


def test_gamma_s_is_bounded_on_both_sides_of_the_tray_drag_bound(made, tmp_path, capsys):
    static = _drag_bound(load_config(None, FIXED))
    # 0.5 k max_overlap (s + D) / (2 s^2 A0 omega) for the defaults: 0.5 x 2.5e4 x 0.2 x 2.6 / (2 x 1.21 x 3 pi)
    assert static * TRAY_DRAG_MARGIN == pytest.approx(0.5 * 2.5e4 * 0.2 * 2.6 / (2 * 1.21 * 3 * np.pi), rel=1e-12)
    bound = TRAY_DRAG_MARGIN * static
    load_config(None, FIXED + [f"substrate.gamma_s={bound * (1 - 1e-9)!r}"])  # 1e-9: far above float64's 1e-16
    with pytest.raises(ConfigError, match="substrate.gamma_s"):
        load_config(None, FIXED + [f"substrate.gamma_s={bound * (1 + 1e-9)!r}"])
    load_config(None, FIXED + ["inclusions.mode=none", f"substrate.gamma_s={10 * bound!r}"])  # no intruder: no bound
    text = TINY.replace("[run]", f"[substrate]\ngamma_s = {2 * bound!r}\n[run]")
    _fails_cleanly(["info", _config_case(text, tmp_path)], "substrate.gamma_s", capsys, made, tmp_path)


def test_the_tray_drag_bound_is_where_runs_fail():
    # the bound's origin (limits.max_tray_drag): at the largest gamma_s the check accepts, the fixed
    # pair runs its first peak of the tray speed (t = 1/4, step 500) without an overlap stop; at 1.1 x
    # the static balance (validation bypassed), the same run stops there with an overlap
    from warpgran.engine.faults import SimulationError
    from warpgran.engine.simulation import Simulation

    cfg = load_config(None, FIXED)
    static = _drag_bound(cfg)
    Simulation(cfg.replace({"substrate.gamma_s": TRAY_DRAG_MARGIN * static}), realisations=[0]).run(steps=700)
    over = dataclasses.replace(cfg, substrate=dataclasses.replace(cfg.substrate, gamma_s=1.1 * static))
    with pytest.raises(SimulationError, match="overlap"):
        Simulation(over, realisations=[0]).run(steps=700)


@pytest.fixture(autouse=True)
def _quiet_warp():
    import warp as wp

    level = wp.config.log_level
    yield
    wp.config.log_level = level  # snapshot lowers Warp's log level for the process


def test_a_foreign_file_of_the_right_ending_is_still_refused_as_not_its_own(made, tmp_path, capsys):
    # the review's order: the ending first, then whose file it is; a GIF whose comment only
    # starts with "warpgran" (not "warpgran <version>") is not warpgran's
    gif = tmp_path / "m.gif"
    gif.write_bytes(b"GIF89a" + b"\x01\x00\x01\x00\x00\x00\x00" + b"\x21\xfe\x12warpgranX not ours\x00" + b"\x3b")
    _fails_cleanly(["snapshot", str(made / "r.h5"), "--movie", "--out", str(gif)], "is not", capsys, made, tmp_path)
