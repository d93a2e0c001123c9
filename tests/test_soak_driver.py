"""validation/soak.py end to end at a tiny size on the CPU: SIGKILL after the first checkpoint,
resume, and the exact checks (no step or sample lost, every number finite).

The soak itself (1e5 cycles) is a GPU run recorded in docs/reliability.md; this test keeps its
driver working. Its statistical checks are reported, not asserted here: with 2 realisations
the standard errors have one degree of freedom.
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _soak(tmp_path, cycles: int, transient: int, reference_cycles: int):
    """Run the driver tiny on the CPU, killed after its first checkpoint; (process, soak.json)."""
    out = tmp_path / "soak"
    cmd = [sys.executable, str(ROOT / "validation" / "soak.py"), "--out", str(out),
           "--set", "box.L=7", "--set", f"run.cycles={cycles}", "--set", f"run.transient_cycles={transient}",
           "--set", "run.realisations=2", "--set", "run.device=cpu",
           "--kill-at-checkpoint", "--kill-after", "120", "--budget", "300", "--checkpoint-every", "0",
           "--reference-cycles", str(reference_cycles), "--reference-realisations", "2",
           "--reference-transient", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    return r, json.loads((out / "soak.json").read_text())


def test_soak_driver_kills_resumes_and_checks(tmp_path):
    r, rec = _soak(tmp_path, cycles=60, transient=1, reference_cycles=10)
    first, second = rec["phases"][0], rec["phases"][1]
    assert first["outcome"] == "killed" and first["cycles_done_after"] >= 1, (rec, r.stderr[-2000:])
    assert second["resume"] and second["outcome"] == "finished"
    checks = rec["checks"]
    assert checks["passed"]["no_step_or_sample_lost"], checks
    assert checks["passed"]["finite"]
    assert checks["passed"]["killed_after_a_checkpoint_and_resumed"]
    assert checks["bed_samples_expected"] > 0 and checks["jump_counts_expected"] > 0
    assert checks["reference_config"] == {"realisations": 2, "cycles": 10, "transient_cycles": 1, "seed": 7}
    # a rerun on the finished directory only checks again; the reference's protocol comes from its
    # own result file, not from this call's arguments
    out = tmp_path / "soak"
    again = subprocess.run([sys.executable, str(ROOT / "validation" / "soak.py"), "--out", str(out),
                            "--set", "box.L=7", "--set", "run.device=cpu", "--reference-transient", "5"],
                           capture_output=True, text=True, timeout=300)
    rec2 = json.loads((out / "soak.json").read_text())
    assert rec2["checks"]["reference_config"]["transient_cycles"] == 1, again.stderr[-2000:]
    assert len(rec2["phases"]) == len(rec["phases"])  # nothing was run again
    assert r.returncode in (0, 1)  # 1 only if a statistical check fired (one degree of freedom here)


def test_soak_driver_without_transient_counts_exactly(tmp_path):
    # no transient: step 0 is no chunk end, so one bed sample fewer (and series point 0 unwritten)
    r, rec = _soak(tmp_path, cycles=30, transient=0, reference_cycles=5)
    checks = rec["checks"]
    assert checks["passed"]["no_step_or_sample_lost"], (checks, r.stderr[-2000:])


def test_soak_budget_stop_is_a_sigterm_that_checkpoints_then_resumes(tmp_path):
    # the driver's budget stop of a resume: SIGTERM at the first checkpoint (so the ensemble's
    # handler is installed), exit 143 -> "stopped"; the resume then finishes from that checkpoint
    from conftest import load_script

    soak = load_script("validation/soak.py")
    out, log = tmp_path / "s.h5", tmp_path / "s.log"
    sets = ["box.L=7", "run.cycles=40", "run.transient_cycles=1", "run.realisations=2", "run.device=cpu"]
    outcome, _ = soak.ensemble(str(ROOT / "validation" / "soak.toml"), out, sets, False, 300.0, log, 0.0,
                               kill_at_checkpoint=True, graceful=True)
    assert outcome == "stopped", log.read_text()[-2000:]
    assert "checkpointed at cycle" in log.read_text() and not out.exists()
    done = soak.cycles_done(out)
    assert done is not None and done >= 1
    outcome, _ = soak.ensemble(str(ROOT / "validation" / "soak.toml"), out, sets, True, 300.0, log, 600.0)
    assert outcome == "finished" and out.exists()
    assert f"resumed at cycle {done}" in log.read_text()


def test_soak_refuses_a_negative_reference_transient(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "validation" / "soak.py"), "--out", str(tmp_path / "s"),
                        "--reference-transient", "-1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--reference-transient" in r.stderr
    assert not (tmp_path / "s" / "soak.json").exists()
