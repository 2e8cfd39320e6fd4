"""Write the FEM descent-profile fixtures of the measured-data loop tests.

``tests/data/loop_fem_profiles/<variant>/`` holds materials.csv and descent_profile.csv in the
exchange format, made by the FEM continuum solver (benchmarks/loop_synthetic.py, write_fem_profile_folder),
and provenance.json (generator, solver settings, slip length, seed, git commit). Two variants:
``wall_friction`` (nearly no-slip walls) and ``free_slip`` (walls that slip freely). The fast
tests read these files; a slow test regenerates them with the FEM and runs the same checks.

    .venv/bin/python benchmarks/make_loop_fem_fixture.py   # about 30 s on 2 cores
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from loop_synthetic import write_fem_profile_folder

from rom.provenance import git_commit

ROOT = Path(__file__).resolve().parents[1] / "tests" / "data" / "loop_fem_profiles"
VARIANTS = {"wall_friction": ("wall_friction",), "free_slip": ()}
SEED = 3


def _modified() -> list[str]:
    """Tracked files that differ from the commit (the data then come from a dirty tree)."""
    out = subprocess.run(
        ["git", "diff", "--name-only", "HEAD"],
        cwd=ROOT.parents[2],
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.split()


def main() -> None:
    for name, effects in VARIANTS.items():
        folder = ROOT / name
        _, prov = write_fem_profile_folder(folder, effects, seed=SEED)
        prov["git_commit"] = git_commit()
        prov["modified_files"] = _modified()
        (folder / "provenance.json").write_text(json.dumps(prov, indent=2) + "\n")
        print(f"{folder}: {prov['wall_s']} s")


if __name__ == "__main__":
    main()
