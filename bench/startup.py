"""Start-up of ``cloudgrid validate`` and ``--help``: whole processes beside their floors, and where the time of
``validate`` goes, in one invocation.

    python bench/startup.py [--reps 11] [--config configs/kitti00.yaml]

- **whole processes** (median and min of ``--reps`` runs after one warm-up, child CPU from ``getrusage``):
  ``python -c pass``, the imports ``validate`` cannot do without (PyYAML, pydantic, and pydantic with one
  model built: ``pydantic.fields`` and the plug-in loader come with the first model), then
  ``cloudgrid --help`` and ``cloudgrid validate CONFIG``. What ``validate`` takes above the last floor is
  the project's: its modules, the declarations the config uses, their models, the validation.
- **phases** of ``validate``, each the minimum over ``--reps`` fresh processes (the minimum: on a shared
  machine the other processes only ever add): the imports, the config read (YAML), the declaration
  imports, the params models' first build, the validation.

Ratios within one invocation are what to compare; the absolute figures move with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = str(ROOT / ".venv" / "bin" / "python")
MODEL = "from pydantic import BaseModel, Field\nclass M(BaseModel):\n    x: float = Field(1.0, gt=0)\nM(x=2.0)\n"
FLOORS = [("python -c pass", "pass"),
          ("import yaml + pydantic.BaseModel", "import yaml\nfrom pydantic import BaseModel"),
          ("... + one model built", "import yaml\n" + MODEL),
          ("... + one model, no plug-in search", "import os\nos.environ['PYDANTIC_DISABLE_PLUGINS'] = '__all__'\n"
           "import yaml\n" + MODEL)]

#: what one fresh process times, phase by phase (printed as JSON)
PHASES = """
import gc, json, sys, time
from pipeline.cli import _fewer_collections
_fewer_collections()
t = [time.perf_counter()]
import yaml; from pydantic import BaseModel; t.append(time.perf_counter())
import pipeline.config as C; from pipeline.entry_point_scan import pydantic_plugin_search_skipped_when_none as skip
from pipeline.registry import all_stages; t.append(time.perf_counter())
with skip():
    table = all_stages(); data, text = C.read_config_file(sys.argv[1]); t.append(time.perf_counter())
    specs = [table[e["stage"]] for e in data["stages"]]; t.append(time.perf_counter())
    for spec in specs:
        spec.params.model_rebuild()
    t.append(time.perf_counter())
    C.load_config(sys.argv[1]); t.append(time.perf_counter())
names = ["imports: yaml, pydantic", "imports: pipeline.config, registry, params", "plug-in scan, catalogue, YAML read",
         "declaration imports (the config's)", "params models' first build", "validation (load_config, warm)"]
print(json.dumps({n: b - a for n, a, b in zip(names, t, t[1:])}))
"""


def whole(cmd: list[str], reps: int) -> tuple[float, float, float]:
    """(median wall, median CPU, min CPU) seconds of ``reps`` runs after a warm-up."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}  # the warm-up writes .pyc
    walls, cpus = [], []
    for i in range(reps + 1):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, check=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if i:
            walls.append(wall)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return statistics.median(walls), statistics.median(cpus), min(cpus)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=11)
    parser.add_argument("--config", default="configs/kitti00.yaml")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, Python {sys.version.split()[0]}, load average {os.getloadavg()[0]:.1f}; "
          f"median (min) of {args.reps} whole processes")
    rows = [(name, [PYTHON, "-c", code]) for name, code in FLOORS]
    rows += [("cloudgrid --help", [PYTHON, "-m", "pipeline.cli", "--help"]),
             (f"cloudgrid validate {args.config}", [PYTHON, "-m", "pipeline.cli", "validate", args.config])]
    for name, cmd in rows:
        wall, cpu, cpu_min = whole(cmd, args.reps)
        print(f"  {name:<48} wall {wall:6.3f} s   cpu {cpu:6.3f} s ({cpu_min:.3f})", flush=True)
    runs = []
    for _ in range(args.reps):
        out = subprocess.run([PYTHON, "-c", PHASES, args.config], cwd=ROOT, capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout.splitlines()[-1]))
    print(f"phases of validate (in-process, min of {args.reps} fresh processes; load {os.getloadavg()[0]:.1f}):")
    for name in runs[0]:
        print(f"  {name:<48} {1000 * min(r[name] for r in runs):6.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
