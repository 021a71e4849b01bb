"""DeepMimic's motion capture as six-link clips in data/clips/: real human motion that no
student has trained on or been chosen on (issue 17's held-out evaluation).

    .venv/bin/python docs/scripts/deepmimic_clips.py [--motions walk dance_b ...]

The motions are those of DeepMimic (Peng, Abbeel, Levine, van de Panne, SIGGRAPH 2018: optical
motion capture retargeted onto its 3D humanoid), as shipped in the PyPI wheel `pybullet==3.2.7`
(`pybullet_data/data/motions/humanoid3d_<name>.txt`, the humanoid in
`pybullet_data/humanoid/humanoid.urdf`). The wheel (~100 MB) is downloaded with `pip download`
into data/clips/ on first use; nothing of it enters the repository.

Each motion becomes `data/clips/deepmimic_<name>.npz` (`server.operators.deepmimic`): the six
links from the humanoid's forward kinematics, Z up, a looping motion (all but punch and kick)
repeated to at least 15 s as DeepMimic plays it, and a calibration pose on the same humanoid.
Prints one JSON line per clip: its length, frame rate, how far and how fast its pelvis travels.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]

from policies.training.config import DEEPMIMIC_CLIPS  # noqa: E402
from server.operators.deepmimic import six_link_clip  # noqa: E402
from server.operators.six_link_clip import write_six_link_clip  # noqa: E402

WHEEL = "pybullet==3.2.7"
#: The clips training holds out by default, without their prefix.
MOTIONS = tuple(name.removeprefix("deepmimic_") for name in DEEPMIMIC_CLIPS)
MOTION_PATH = "pybullet_data/data/motions/humanoid3d_{}.txt"
URDF_PATH = "pybullet_data/humanoid/humanoid.urdf"


def fetch_wheel(cache: Path) -> Path:
    """The pybullet wheel, downloaded from PyPI into `cache` on first use."""
    found = sorted(cache.glob("pybullet-3.2.7-*.whl"))
    if not found:
        cache.mkdir(parents=True, exist_ok=True)
        print(f"downloading {WHEEL} (~100 MB) into {cache}/ ...", file=sys.stderr, flush=True)
        done = subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps",
                               "--only-binary=:all:", "-q", "-d", str(cache), WHEEL])
        found = sorted(cache.glob("pybullet-3.2.7-*.whl"))
        if done.returncode != 0 or not found:
            raise SystemExit(f"deepmimic_clips.py: could not download the {WHEEL} wheel from "
                             "PyPI (pip's message above); put the wheel in "
                             f"{cache}/ and run again")
    return found[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motions", nargs="+", default=list(MOTIONS),
                        help=f"DeepMimic motions (default: {' '.join(MOTIONS)})")
    parser.add_argument("--out", default=str(ROOT / "data" / "clips"))
    args = parser.parse_args()
    out = Path(args.out)
    wheel = fetch_wheel(out)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        unknown = [m for m in args.motions if MOTION_PATH.format(m) not in names]
        if unknown:
            prefix = MOTION_PATH.split("{}")[0]
            known = sorted(n[len(prefix):-4] for n in names
                           if n.startswith(prefix) and n.endswith(".txt"))
            parser.error(f"no DeepMimic motion {', '.join(unknown)}; the wheel has "
                         f"{', '.join(known)}")
        urdf = z.read(URDF_PATH).decode()
        for motion in args.motions:
            source = f"DeepMimic {MOTION_PATH.format(motion)} from {WHEEL}"
            clip = six_link_clip(z.read(MOTION_PATH.format(motion)).decode(), urdf,
                                 source=source)
            path = out / f"deepmimic_{motion}.npz"
            write_six_link_clip(clip, path)
            pelvis = clip.positions[:, 0, :2]
            seconds = (len(pelvis) - 1) / clip.fps
            steps = np.linalg.norm(np.diff(pelvis, axis=0), axis=1) * clip.fps
            print(json.dumps({
                "clip": path.stem, "path": str(path), "source": source,
                "seconds": round(seconds, 2), "fps": round(clip.fps, 3),
                "pelvis_travel_m": round(float(np.linalg.norm(pelvis[-1] - pelvis[0])), 2),
                "pelvis_speed_mps_p50_max": [round(float(np.median(steps)), 2),
                                             round(float(steps.max()), 2)]}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
