"""A bed for Nsight Compute: warm up, then 32 steps (two rebuilds) between cuProfilerStart/Stop.

    python validation/profile_step.py [R] [ENGINE] [NUMBERING] [WARPS]   # run.engine (default hashgrid),
                                      # scene.numbering (default lattice), EngineOptions.contact_warps (0)

    ncu --profile-from-start off --graph-profiling node --print-summary per-kernel \\
        --metrics gpu__time_duration.sum,dram__bytes_read.sum,dram__bytes_write.sum,... \\
        python validation/profile_step.py R

The default config's bed (phi = 0.75, L = 32) with R realisations on cuda:0; the numbers it gave
are in docs/benchmarks.md ("Roofline, measured with Nsight Compute").
"""

import ctypes
import sys

import warp as wp

from warpgran.config.loading import load_config
from warpgran.engine.options import EngineOptions
from warpgran.engine.simulation import Simulation

wp.config.quiet = True
R = int(sys.argv[1]) if len(sys.argv) > 1 else 1024
engine = sys.argv[2] if len(sys.argv) > 2 else "hashgrid"
numbering = sys.argv[3] if len(sys.argv) > 3 else "lattice"
warps = int(sys.argv[4]) if len(sys.argv) > 4 else 0  # the wide step's contact warps (warpgran.engine.wide)
sim = Simulation(load_config(None, {"grains.phi": 0.75, "run.realisations": R, "run.device": "cuda:0", "box.L": 32.0,
                                    "run.engine": engine, "scene.numbering": numbering}),
                 options=EngineOptions(contact_warps=warps))
sim.run(steps=64)  # compiles, captures the chunk graph and warms the caches
wp.synchronize()
cuda = ctypes.CDLL("libcuda.so.1")
cuda.cuProfilerStart()
sim.run(steps=32)
wp.synchronize()
cuda.cuProfilerStop()
print("profiled R =", R, "rebuild_every", sim.rebuild_every, "engine", sim.path, "numbering", numbering,
      "contact_warps", warps)
