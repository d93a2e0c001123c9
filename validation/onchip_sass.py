"""What a step kernel is made of, instruction by instruction, without a GPU (issue 29 item 2).

    python validation/onchip_sass.py [--kernel onchip|step|wide [--warps 7]] [--scene bed] [--phi 0.75] [--L 32]
        [--precision float32] [--list block|grid] [--lanes 1024] [--arch 90] [--set KEY=VALUE ...]
        [--without noise tray images] [--executed NCU_SOURCE.csv [--realisations R]]
        [--nvdisasm PATH] [--cuobjdump PATH] [--json out.json]

Builds the kernel a run of the scene would launch (a CPU ``Simulation`` of the config, not
relaxed, gives the step variant, the particle count and the grid: ``--kernel onchip`` is
:func:`warpgran.engine.onchip.onchip_kernel` with ``--lanes`` lanes a block and the Verlet list
built in the block (``--list block``, what ``auto`` picks on a card for L = 32) or before the
launch (``grid``); ``--kernel step`` is the HashGrid path's
:func:`warpgran.engine.integrate.step_kernel`, ``--kernel wide`` its wide step
:func:`warpgran.engine.wide.wide_step_kernel` with ``--warps`` contact warps), compiles it ahead of time for sm_ARCH with
Warp's own NVRTC (``wp.compile_aot_module``, line information on), and reads the machine code
(SASS) with ``nvdisasm --print-line-info-inline`` and its resources with ``cuobjdump
-res-usage``. Both tools come with the CUDA toolkit, or as the wheels ``nvidia-cuda-nvdisasm``
and ``nvidia-cuda-cuobjdump``; no CUDA driver is needed.

Each instruction is attributed, through the line table, to the statement of the kernel's own
body it comes from: its outermost frame in the kernel's file (onchip.py: ``forces``, ``advance``,
the list build's ``cell_slots``, ``take_counts``, ``cell_places``, ``list_lanes``, the tile loads and stores,
``wp.tid``; integrate.py for the step kernel: ``neighbour_sum``, ``advance``, where a function of
the same file inlined into ``advance`` may show under its own name, ``check_skin``). The
frames below that are not used: Warp 1.20's line table names the wrong file or a line past a
file's end for many inlined functions (``space.minimum_image`` appears as a line 578 of
neighbors.py), while the kernel body's own lines check. What the parts of a step cost is asked
instead by compiling the kernel again without them (``--without noise tray images``: the step
variant's compile-time switches, :class:`warpgran.engine.integrate.StepVariant`) and printing the
differences.

With ``--executed`` it reads Nsight Compute's per-instruction counts of the same kernel run on a
card (``ncu --section SourceCounters --page source --print-source sass --csv``, the
``ncu_source`` stage of validation/gpu_call.sh), checks that every counted address holds the
same opcode in this build (the card's Warp compiles the same source with the same NVRTC), and
prints the thread instructions executed per particle-step by kernel statement: the dynamic
census that issue 29 item 2 asks for.

These are **static** counts: instructions in the code, not instructions executed. A loop body
is counted once (the neighbour loop runs over a particle's whole list every step), a branch's
both sides are counted, and the list build runs once a launch of 16 steps. So they say where the
code is and what kind it is (address arithmetic against floating point, shared against global
memory, spills), not the time; Nsight Compute's executed counts (``sm__inst_executed``,
docs/benchmarks.md) are the dynamic side.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from dataclasses import asdict, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

ENGINE = ROOT / "warpgran" / "engine"

#: opcode (before the first dot) -> class; anything else is "other"
CLASSES = {
    "fp32": "FADD FMUL FFMA FMNMX FSETP FSEL FCHK MUFU FRND FSET FSWZADD",
    "fp64": "DADD DMUL DFMA DSETP DMNMX",
    "integer": "IMAD IADD3 IADD ISETP LEA LOP3 LOP SHF SHL SHR VIADD IABS VIMNMX IMNMX POPC FLO BMSK SGXT IMUL "
               "ISCADD BREV UIADD3 UIMAD USHF UISETP ULEA ULOP3 USEL UMOV UPRMT UFLO UPOPC UBMSK USGXT ULOP",
    "move": "MOV SEL PRMT CS2R S2R S2UR R2UR HFMA2 P2R R2P PLOP3 SHFL NOP VOTE VOTEU UPLOP3",
    "convert": "F2I I2F F2F I2FP F2FP I2I",
    "shared": "LDS STS ATOMS LDSM",
    "global": "LDG STG ATOMG RED LD ST ATOM",
    "local": "LDL STL",
    "constant": "LDC ULDC",
    "control": "BRA BSSY BSYNC BAR EXIT CALL RET WARPSYNC BREAK BPT YIELD JMP JMX ACQBULK",
}
OPCODE_CLASS = {op: cls for cls, ops in CLASSES.items() for op in ops.split()}
COLUMNS = list(CLASSES) + ["other"]

_LINE = re.compile(r'//## File "([^"]+)", line (\d+)(?: inlined at "([^"]+)", line (\d+))?')
_INSTR = re.compile(r"^\s*/\*([0-9a-f]+)\*/\s+(.*?)\s*;")


def opcode(text: str) -> str:
    """The opcode of one SASS instruction's text (``@P0 FADD.FTZ R1, R2, R3`` -> ``FADD``)."""
    words = text.split()
    if words and words[0].startswith("@"):
        words = words[1:]
    return words[0].split(".")[0] if words else ""


def frames(group: list[tuple[str, int, str | None, int | None]]) -> list[tuple[str, int]]:
    """The (file, line) frames of one instruction, innermost first, from nvdisasm's ``//## File``
    lines before it (each ``A, line a inlined at B, line b``, innermost first)."""
    out: list[tuple[str, int]] = []
    for fa, la, fb, lb in group:
        for f, line in ((fa, la), (fb, lb)):
            if f and (not out or out[-1] != (f, line)):
                out.append((f, line))
    return out


def statement(line: int, source_lines: list[str]) -> str:
    """The kernel body's statement at ``line``, as the table names it: the call it makes
    (``forces``, ``wp.tile_assign``) or its first words."""
    text = source_lines[line - 1].strip() if 0 < line <= len(source_lines) else "?"
    m = re.match(r"(?:[\w, \[\]]+=\s*)?([\w.]+)\(", text)
    return m.group(1) if m else " ".join(text.split()[:3]).rstrip(":")


def part_of(chain: list[tuple[str, int]], kernel_lines: list[str], kernel_file: Path) -> str:
    """The statement of the kernel's own body that an instruction with frames ``chain`` comes
    from: its outermost frame in ``kernel_file`` (onchip.py: ``forces``, ``advance``, the list
    build, tile loads and stores); ``-`` where the chain has none."""
    lines = [line for f, line in chain if Path(f) == kernel_file]
    return statement(lines[-1], kernel_lines) if lines else "-"


def listing(sass: str, kernel_lines: list[str], kernel_file: Path = ENGINE / "onchip.py") -> list[tuple[int, str, str]]:
    """(address, kernel statement, opcode) of every instruction of ``nvdisasm
    --print-line-info-inline`` text, in order."""
    out = []
    group: list = []
    key = "-"
    for raw in sass.splitlines():
        m = _LINE.search(raw)
        if m:
            if not group or group[-1] is None:
                group = []
            group.append((m.group(1), int(m.group(2)), m.group(3), int(m.group(4)) if m.group(4) else None))
            continue
        m = _INSTR.match(raw)
        if m:
            if group and group[-1] is not None:
                key = part_of(frames(group), kernel_lines, kernel_file)
                group.append(None)  # the next //## line starts a new group
            out.append((int(m.group(1), 16), key, opcode(m.group(2))))
    return out


def attribute(sass: str, kernel_lines: list[str], kernel_file: Path = ENGINE / "onchip.py") -> dict[str, Counter]:
    """Instruction counts by kernel statement and class from ``nvdisasm --print-line-info-inline`` text."""
    table: dict[str, Counter] = {}
    for _, key, op in listing(sass, kernel_lines, kernel_file):
        table.setdefault(key, Counter())[OPCODE_CLASS.get(op, "other")] += 1
    return table


def executed_counts(csv_text: str) -> list[tuple[int, str, float, float | None]]:
    """(address, SASS text, warp instructions executed, thread instructions executed or None) of
    each row of Nsight Compute's source page of one kernel (``ncu --section SourceCounters --page
    source --print-source sass --csv``); lines that are not its table are skipped. Raises
    ValueError naming the header it saw when no such table is found."""
    import csv

    rows, header, seen = [], None, []
    for rec in csv.reader(line for line in csv_text.splitlines() if line.startswith('"')):
        if "Address" in rec and any("Instructions Executed" in c for c in rec):
            header = rec
            seen.append(rec)
            continue
        if header is None or len(rec) != len(header):
            continue
        col = dict(zip(header, rec))
        try:
            address = int(col["Address"], 0) if col["Address"].lower().startswith("0x") else int(col["Address"], 16)
            warp = float(col["Instructions Executed"].replace(",", ""))
            thread = col.get("Thread Instructions Executed")
            rows.append((address, col.get("Source", ""), warp, float(thread.replace(",", "")) if thread else None))
        except (KeyError, ValueError):
            continue
    if not rows:
        raise ValueError("no source table with 'Address' and 'Instructions Executed' columns in the ncu output"
                         + (f" (header seen: {seen[0]})" if seen else ""))
    return rows


def executed_table(code: list[tuple[int, str, str]], counts, issued: bool = False) -> dict[str, float]:
    """Thread instructions executed by kernel statement: ``counts`` (:func:`executed_counts`) matched
    to this build's ``code`` (:func:`listing`) by address (offsets from the kernel's start; absolute
    addresses are shifted by the smallest). The card's kernel must be this build's: every counted
    address must hold the same opcode here (else ValueError). ``issued``: 32 per warp instruction
    instead (the lanes of a warp an instruction occupies, active or not: ``sm__inst_executed`` x
    32, the basis of the 1270 a particle-step that docs/benchmarks.md quotes for 85750b7)."""
    by_address = {a: (key, op) for a, key, op in code}
    table: dict[str, float] = {}

    def mismatches(rows):
        return [(a, text) for a, text, *_ in rows if a not in by_address or opcode(text) != by_address[a][1]]

    wrong = mismatches(counts)
    if wrong and counts:  # addresses from the kernel's load address, not from its start: shift them
        base = min(a for a, *_ in counts)
        shifted = [(a - base, *rest) for a, *rest in counts]
        if len(mismatches(shifted)) < len(wrong):
            counts, wrong = shifted, mismatches(shifted)
    if wrong:
        a, text = wrong[0]
        raise ValueError(f"{len(wrong)} of {len(counts)} counted instructions differ from this build's SASS "
                         f"(first at 0x{a:x}: {text!r}): the card ran another kernel")
    for a, _, warp, thread in counts:
        key = by_address[a][0]
        table[key] = table.get(key, 0.0) + (thread if thread is not None and not issued else 32.0 * warp)
    return table


def resources(text: str) -> dict[str, int]:
    """REG, STACK, SHARED, LOCAL of the first function in ``cuobjdump -res-usage`` text."""
    m = re.search(r"Function [^:]+:\s*\n\s*(.*)", text)
    fields = dict(re.findall(r"(\w+):(\d+)", m.group(1))) if m else {}
    return {k.lower(): int(v) for k, v in fields.items() if k in ("REG", "STACK", "SHARED", "LOCAL")}


def find_tool(name: str, given: str | None) -> str:
    """A CUDA binary tool: ``given``, else on PATH, else in the ``nvidia`` wheels' ``bin``."""
    if given:
        return given
    found = shutil.which(name)
    if found:
        return found
    spec = importlib.util.find_spec("nvidia")
    for base in (spec.submodule_search_locations or []) if spec else []:
        for cand in sorted(Path(base).glob(f"*/bin/{name}")):
            return str(cand)
    raise FileNotFoundError(f"{name} not found: install the CUDA toolkit or `pip install nvidia-cuda-{name}`, "
                            f"or pass --{name} PATH")


def build_kernel(args):
    """A function of a step variant giving the warp kernel a run of the scene launches, the run's
    variant, the block size, a description, the particles of a realisation and the steps of a launch."""
    import warp as wp

    from warpgran.config.loading import load_config
    from warpgran.engine import onchip, wide
    from warpgran.engine.integrate import step_kernel, step_variants
    from warpgran.engine.simulation import Simulation
    from warpgran.tools.bench import SCENES

    cfg = load_config(None, SCENES[args.scene] + [f"grains.phi={args.phi}", f"box.L={args.L}",
                                                  f"run.precision={args.precision}", "run.realisations=1",
                                                  "run.device=cpu"] + args.set)
    sim = Simulation(cfg, device="cpu", relax=False)
    scalar = wp.float64 if args.precision == "float64" else wp.float32
    variant = step_variants(cfg, sim.n_apart, sim.options.gather)["run"]
    what = f"{args.scene}, phi = {args.phi}, L = {args.L:g} ({sim.n} particles), {args.precision}"
    if args.kernel == "step":  # a launch is one step
        return (lambda v: step_kernel(scalar, v)[1]), variant, 256, \
            f"HashGrid step kernel, {what}, gather = {variant.gather}", sim.n, 1
    if args.kernel == "wide":  # a launch is one step, a block 32 particles over warps + 1 warps
        rows = sim.lists[0].capacity
        return (lambda v: wide.wide_step_kernel(scalar, v, args.warps, rows)), variant, \
            wide.block_threads(args.warps), f"wide step kernel, {what}, {args.warps} contact warps", sim.n, 1
    cells = sim.layout.cells if args.list == "block" else 0
    # the lanes a card's run takes (OnChip: block_dim, and at least a warp as the launch bound)
    lanes = args.lanes if args.lanes is not None else onchip.cuda_block_dim(sim.n)
    args.lanes, args.cells = lanes, cells  # recorded with the table
    return (lambda v: onchip.onchip_kernel(scalar, v, sim.n, max(lanes, 32), cells)), variant, lanes, \
        f"on-chip kernel, {what}, {lanes} lanes, list {args.list}", sim.n, sim.rebuild_every


#: --without NAME -> the StepVariant field it turns off
WITHOUT = {"noise": "noise", "tray": "tray", "images": "track_images"}


def compile_sass(kernel, block_dim: int, arch: int, nvdisasm: str, cuobjdump: str) -> tuple[str, dict]:
    """SASS text with inline line information and the resources of ``kernel`` built for sm_``arch``."""
    import warp as wp

    # line information changes the line table only, not the code (NVRTC's -lineinfo); the
    # kernel's module options are put back afterwards (the kernel is cached for the process)
    options = kernel.module.options
    saved = {k: options[k] for k in ("block_dim", "lineinfo") if k in options}
    options.update(block_dim=block_dim, lineinfo=True)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cubins = [p for p in wp.compile_aot_module(kernel.module, arch=arch, module_dir=tmp, use_ptx=False)
                      if str(p).endswith(".cubin")]
            if not cubins:
                raise RuntimeError(f"no cubin for sm_{arch} (NVRTC may not support it)")
            sass = subprocess.run([nvdisasm, "--print-line-info-inline", "--print-code", str(cubins[0])],
                                  capture_output=True, text=True, check=True).stdout
            res = subprocess.run([cuobjdump, "-res-usage", str(cubins[0])], capture_output=True, text=True,
                                 check=True).stdout
    finally:
        for k in ("block_dim", "lineinfo"):
            options.pop(k, None)
        options.update(saved)
    return sass, resources(res)


def provenance(tools: tuple[str, str]) -> dict:
    """What a record was made with: the commit of this checkout (``+`` if its tree differs), the
    UTC time, and nvdisasm's version."""
    import datetime

    def run(*cmd):
        try:
            return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=30).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = run("git", "rev-parse", "--short", "HEAD")
    dirty = bool(run("git", "status", "--porcelain", "--untracked-files=no"))
    version = run(tools[0], "--version").splitlines()
    return {"commit": commit + ("+" if commit and dirty else ""), "nvdisasm": version[-1] if version else "",
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def print_table(title: str, res: dict, table: dict[str, Counter]) -> None:
    print(f"# {title}")
    print(f"# registers {res.get('reg', '?')}, stack {res.get('stack', '?')} B, static shared "
          f"{res.get('shared', '?')} B; static SASS instructions (in the code, not executed)")
    print("| kernel statement | all | " + " | ".join(COLUMNS) + " |")
    print("| --- " * (len(COLUMNS) + 2) + "|")
    total = Counter()
    for key in sorted(table, key=lambda k: -sum(table[k].values())):
        c = table[key]
        total.update(c)
        print(f"| {key} | {sum(c.values())} | " + " | ".join(str(c[k]) for k in COLUMNS) + " |")
    print(f"| **all** | {sum(total.values())} | " + " | ".join(str(total[k]) for k in COLUMNS) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="validation/onchip_sass.py", description=__doc__.splitlines()[0])
    ap.add_argument("--kernel", choices=("onchip", "step", "wide"), default="onchip")
    ap.add_argument("--warps", type=int, default=7, help="--kernel wide: its contact warps (default 7)")
    ap.add_argument("--scene", choices=("bed", "fixed", "free", "mixture"), default="bed")
    ap.add_argument("--phi", type=float, default=0.75, help="grains.phi (default 0.75)")
    ap.add_argument("--L", type=float, default=32.0, help="box.L [sigma_g] (default 32)")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--list", choices=("block", "grid"), default="block",
                    help="on-chip: the Verlet list built in the block (default) or before the launch")
    ap.add_argument("--lanes", type=int, help="on-chip lanes a block (default: a card run's, one a particle in "
                                              "whole warps up to 1024: 992 for the L = 32 bed)")
    ap.add_argument("--arch", type=int, default=90, help="compute capability to compile for (default 90: H100, H200)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--nvdisasm", help="path of nvdisasm (default: PATH, then the nvidia-cuda-nvdisasm wheel)")
    ap.add_argument("--cuobjdump", help="path of cuobjdump (default: PATH, then the nvidia-cuda-cuobjdump wheel)")
    ap.add_argument("--without", nargs="+", choices=sorted(WITHOUT), default=[],
                    help="also compile the kernel without these parts and print the differences")
    ap.add_argument("--executed", type=Path, metavar="CSV",
                    help="Nsight Compute's source page of this kernel on a card (the ncu_source stage of "
                         "validation/gpu_call.sh): also print the instructions executed per statement")
    ap.add_argument("--realisations", type=int, default=1024,
                    help="with --executed: the realisations of the profiled launch (default 1024, as "
                         "validation/profile_step.py 1024)")
    ap.add_argument("--json", help="write the table here")
    args = ap.parse_args(argv)
    if args.lanes is not None and not 1 <= args.lanes <= 1024:
        ap.error(f"--lanes {args.lanes}: expected 1 to 1024")
    import warp as wp

    from warpgran.config.sections import ConfigError
    from warpgran.ensemble.arguments import quiet_warp

    quiet_warp()
    wp.init()
    try:
        tools = find_tool("nvdisasm", args.nvdisasm), find_tool("cuobjdump", args.cuobjdump)
        make, variant, block_dim, title, n_particles, steps_per_launch = build_kernel(args)
    except (FileNotFoundError, ConfigError, ValueError) as e:
        ap.error(str(e))
    kernel_file = ENGINE / {"onchip": "onchip.py", "step": "integrate.py", "wide": "wide.py"}[args.kernel]
    kernel_lines = kernel_file.read_text().splitlines()
    sass, res = compile_sass(make(variant), block_dim, args.arch, *tools)
    table = attribute(sass, kernel_lines, kernel_file)
    title = f"{title}, sm_{args.arch}, warp {wp.__version__}"
    print_table(title, res, table)
    words = list(sys.argv[1:] if argv is None else argv)
    record = {"creator": "validation/onchip_sass.py", "argv": ["python", "validation/onchip_sass.py", *words],
              "title": title, **provenance(tools), "warp": wp.__version__, "arch": args.arch, "kernel": args.kernel,
              "lanes": block_dim, "cells": getattr(args, "cells", 0),
              "variant": asdict(variant), "particles": n_particles, "resources": res,
              "parts": [{"statement": k, **c} for k, c in table.items()], "without": {}}
    if args.without:
        steps = {"onchip": ("forces", "advance"), "step": ("neighbour_sum", "advance"),
                 "wide": ("draw", "finish")}[args.kernel]
        base = {k: sum(table.get(k, Counter()).values()) for k in steps}
        base_all = sum(sum(c.values()) for c in table.values())
        print(f"\n# the same kernel compiled without a part (static instructions; change from the run's kernel)")
        print(f"| without | all | {steps[0]} | {steps[1]} | registers | stack [B] |")
        print("| --- | --- | --- | --- | --- | --- |")
        for name in args.without:
            sass_w, res_w = compile_sass(make(replace(variant, **{WITHOUT[name]: False})), block_dim, args.arch,
                                         *tools)
            t = attribute(sass_w, kernel_lines, kernel_file)
            n_all = sum(sum(c.values()) for c in t.values())
            n = {k: sum(t.get(k, Counter()).values()) for k in steps}
            record["without"][name] = {"all": n_all, **n, "resources": res_w}
            print(f"| {name} | {n_all} ({n_all - base_all:+d}) | " +
                  " | ".join(f"{n[k]} ({n[k] - base[k]:+d})" for k in steps) +
                  f" | {res_w.get('reg', '?')} | {res_w.get('stack', '?')} |")
    if args.executed is not None:
        try:
            counts = executed_counts(args.executed.read_text())
            code = listing(sass, kernel_lines, kernel_file)
            done, issued = executed_table(code, counts), executed_table(code, counts, issued=True)
        except (OSError, ValueError) as e:
            ap.error(f"--executed {args.executed}: {e}")
        per = args.realisations * n_particles * steps_per_launch  # particle-steps of one launch
        print(f"\n# executed on the card ({args.executed.name}): per particle-step, one launch of "
              f"{steps_per_launch} steps x {args.realisations} realisations x {n_particles} particles; thread "
              f"instructions (active lanes) and issued (32 a warp instruction)")
        print("| kernel statement | thread instructions | share | issued | active lanes |")
        print("| --- | --- | --- | --- | --- |")
        total, total_issued = sum(done.values()), sum(issued.values())
        for key in sorted(done, key=lambda k: -done[k]):
            print(f"| {key} | {done[key] / per:.1f} | {done[key] / total:.1%} | {issued[key] / per:.1f} "
                  f"| {done[key] / issued[key]:.0%} |")
        print(f"| **all** | {total / per:.1f} | 100% | {total_issued / per:.1f} | {total / total_issued:.0%} |")
        record["executed"] = {"source": args.executed.name, "particle_steps": per,
                              "per_particle_step": {k: v / per for k, v in done.items()},
                              "issued_per_particle_step": {k: v / per for k, v in issued.items()}}
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
