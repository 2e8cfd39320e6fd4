"""Kernel A/B: phase B of slab_silo (N = 20 000, settled checkpoint) with the dem_core of a
given source tree, e.g. a ``git worktree`` of an older commit, one process per run.

    git worktree add /tmp/old <commit>
    for r in 1 2 3; do for t in /tmp/old "$PWD"; do
        .venv/bin/python benchmarks/bench_dem_kernel_ab.py $t 1 5000; done; done

Prints wall and CPU seconds, million particle-steps/s and a checksum of the positions (equal
checksums: the trees compute the same trajectory). Arguments: TREE THREADS STEPS [N [FILE]].
"""

import hashlib
import sys
import time

tree = sys.argv[1]
sys.path.insert(0, tree)
import numpy as np  # noqa: E402

import dem_core as dc  # noqa: E402

assert dc.__file__.startswith(tree), dc.__file__
th = int(sys.argv[2])
steps = int(sys.argv[3])
n = sys.argv[4] if len(sys.argv) > 4 else "20000"
path = sys.argv[5] if len(sys.argv) > 5 else f"benchmarks/_work/slab_silo_N{n}_settled.h5"
s = dc.Simulation.load(path, threads=th)
s.run(2)  # compile / load the cache and start the threads outside the timing
s = dc.Simulation.load(path, threads=th)
t0 = time.perf_counter()
c0 = time.process_time()
s.run(steps)
w = time.perf_counter() - t0
c = time.process_time() - c0
chk = hashlib.sha1(np.ascontiguousarray(s.array("x")).tobytes()).hexdigest()[:12]
print(f"{tree} th={th} wall {w:.2f} cpu {c:.2f} {s.n_particles * steps / w / 1e6:.2f} M/s  x {chk}")
