"""validation/onchip_sass.py: the static SASS census of a step kernel (issue 29 item 2).

The parser is checked on a hand-written nvdisasm listing whose counts are known; the whole tool
runs where nvdisasm and cuobjdump are installed (the CUDA toolkit, or the ``sass`` extra's
wheels, which ``.[test]`` installs on Linux x86-64): Warp's NVRTC compiles for sm_90 without a
GPU or a CUDA driver.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import load_script

sass = load_script("validation/onchip_sass.py")
ONCHIP = str(sass.ENGINE / "onchip.py")
TILE = "/x/warp/native/tile.h"

#: onchip.py's kernel body: forces(...) and advance(...) calls, by line
KERNEL = sass.ENGINE.joinpath("onchip.py").read_text().splitlines()
FORCES = next(i + 1 for i, t in enumerate(KERNEL) if t.strip().startswith("forces(p, lst, rec"))
ADVANCE = next(i + 1 for i, t in enumerate(KERNEL) if t.strip().startswith("advance(p, lst, rec"))

LISTING = f"""
\t.target\tsm_90
onchip_kernel:
\t//## File "{TILE}", line 10 inlined at "{TILE}", line 20
\t//## File "{TILE}", line 20 inlined at "{ONCHIP}", line {FORCES}
\t//## File "{ONCHIP}", line {FORCES}
        /*0000*/                   FFMA R1, R2, R3, R4 ;
        /*0010*/               @P0 LDS.64 R2, [R5] ;
        /*0020*/                   IMAD.WIDE R4, R5, 0x4, R6 ;
.L_x_1:
\t//## File "{ONCHIP}", line {ADVANCE}
        /*0030*/                   MUFU.SIN R1, R2 ;
        /*0040*/                   STL [R1+0x8], R2                            (*"SpillRefill"*);
        /*0050*/                   BAR.SYNC.DEFER_BLOCKING 0x0 ;
        /*0060*/                   EXIT ;
"""


def test_opcodes_and_classes():
    assert sass.opcode("@!P1 FADD.FTZ R1, R2, R3") == "FADD"
    assert sass.opcode("IMAD.MOV.U32 R1, RZ, RZ, R2") == "IMAD"
    assert [sass.OPCODE_CLASS[o] for o in ("FFMA", "DFMA", "LEA", "LDS", "LDG", "STL", "BAR", "ULDC")] == \
        ["fp32", "fp64", "integer", "shared", "global", "local", "control", "constant"]


def test_each_instruction_counts_under_its_kernel_statement():
    # the outermost onchip.py frame names the statement; inlined Warp header frames beneath it
    # do not; a new //## group after instructions starts a new attribution
    table = sass.attribute(LISTING, KERNEL)
    assert set(table) == {"forces", "advance"}
    assert dict(table["forces"]) == {"fp32": 1, "shared": 1, "integer": 1}
    assert dict(table["advance"]) == {"fp32": 1, "local": 1, "control": 2}


def test_frames_are_innermost_first_without_repeats():
    group = [(TILE, 10, TILE, 20), (TILE, 20, ONCHIP, 7), (ONCHIP, 7, None, None)]
    assert sass.frames(group) == [(TILE, 10), (TILE, 20), (ONCHIP, 7)]


def test_resources_of_cuobjdump():
    text = (" Function onchip_kernel_forward:\n  REG:64 STACK:80 SHARED:13312 LOCAL:0 CONSTANT[0]:1896 "
            "TEXTURE:0\n")
    assert sass.resources(text) == {"reg": 64, "stack": 80, "shared": 13312, "local": 0}


def _tools():
    try:
        return sass.find_tool("nvdisasm", None), sass.find_tool("cuobjdump", None)
    except FileNotFoundError:
        return None


@pytest.mark.skipif(_tools() is None, reason="needs nvdisasm and cuobjdump (the CUDA toolkit or the sass extra)")
def test_the_on_chip_kernel_compiles_for_sm_90_and_its_noise_has_a_price(tmp_path, capsys):
    out = tmp_path / "sass.json"
    assert sass.main(["--L", "16", "--without", "noise", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    parts = {p["statement"]: p for p in rec["parts"]}
    # a step is the kernel body's forces and advance calls, the contact law floating point
    assert {"forces", "advance", "wp.tile_load", "pack", "store"} <= set(parts)  # store: unpack, then the tile stores
    assert parts["forces"]["fp32"] > 0 and rec["resources"]["reg"] > 0
    # compiled without noise, the integrator step loses Philox and Box-Muller (and nothing else
    # of the step's code grows by as much)
    total = sum(v for p in rec["parts"] for k, v in p.items() if k != "statement")
    without = rec["without"]["noise"]
    assert without["advance"] < sum(v for k, v in parts["advance"].items() if k != "statement")
    assert without["all"] < total
    assert "| noise |" in capsys.readouterr().out


@pytest.mark.skipif(_tools() is None, reason="needs nvdisasm and cuobjdump (the CUDA toolkit or the sass extra)")
def test_the_wide_step_compiles_for_sm_90_with_its_noise_apart(tmp_path):
    # the wide step's census names its kernel's two calls: the threads' draw before the barrier
    # (a contact term, or the noise) and the noise warp's finish after it; without noise the
    # draw loses Philox and Box-Muller and the finish is about the same
    out = tmp_path / "wide.json"
    assert sass.main(["--kernel", "wide", "--warps", "3", "--L", "16", "--without", "noise", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    parts = {p["statement"]: sum(v for k, v in p.items() if k != "statement") for p in rec["parts"]}
    assert {"draw", "finish", "wp.tile_scatter_masked"} <= set(parts)
    assert rec["lanes"] == 128 and rec["kernel"] == "wide"
    # Philox's ten rounds and Box-Muller: about 300 instructions at warp-lang 1.20.1 (2026-12-24); half as the bound
    assert rec["without"]["noise"]["draw"] < parts["draw"] - 150


def test_executed_counts_are_matched_to_this_builds_code_by_address():
    # Nsight Compute's source page (one kernel): its rows matched by address to the listing,
    # thread counts summed per statement; a row whose opcode differs from this build's is refused
    code = sass.listing(LISTING, KERNEL)
    assert [a for a, *_ in code] == [0x0, 0x10, 0x20, 0x30, 0x40, 0x50, 0x60]
    page = "\n".join([
        "==PROF== Connected to process 1",
        '"Address","Source","Instructions Executed","Thread Instructions Executed"',
        '"0x00000000","FFMA R1, R2, R3, R4","10","320"',
        '"0x00000010","@P0 LDS.64 R2, [R5]","10","160"',
        '"0x00000030","MUFU.SIN R1, R2","2","64"',
        '"0x00000060","EXIT","1",""',
        "profiled R = 1024"])
    counts = sass.executed_counts(page)
    assert counts[0] == (0, "FFMA R1, R2, R3, R4", 10.0, 320.0) and counts[-1][3] is None
    table = sass.executed_table(code, counts)
    assert table == {"forces": 480.0, "advance": 64.0 + 32.0}  # a missing thread count: 32 a warp instruction
    # issued: 32 lanes a warp instruction whether active or predicated off (the LDS.64's 160 of 320)
    assert sass.executed_table(code, counts, issued=True) == {"forces": 640.0, "advance": 64.0 + 32.0}
    with pytest.raises(ValueError, match="differ from this build"):
        sass.executed_table(code, [(0x10, "FADD R1, R2, R3", 1.0, 32.0)])
    with pytest.raises(ValueError, match="no source table"):
        sass.executed_counts('"Kernel Name","Metric"\n"x","y"\n')


def test_executed_counts_at_absolute_addresses_are_shifted_to_the_kernels_start():
    # a profiler may print load addresses: the same rows offset by the kernel's base still match
    code = sass.listing(LISTING, KERNEL)
    base = 0x7F0000
    counts = [(base + 0x0, "FFMA R1, R2, R3, R4", 10.0, 320.0), (base + 0x30, "MUFU.SIN R1, R2", 2.0, 64.0)]
    assert sass.executed_table(code, counts) == {"forces": 320.0, "advance": 64.0}
