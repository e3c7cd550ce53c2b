#!/usr/bin/env python3
"""Plausibility check of a two-sensor hinge (no ground truth) against an outside filter.

Runs VQF (the `vqf` package in the set-up's venv) 6D and 9D on both sensors of an imu-csv
recording and compares, about the child-side hinge axis:
  - our estimates CSV's `<joint>.angle` and the twist of our own `quat6d` relative rotation;
  - the twist of VQF's relative rotation (6D and 9D) since the first row;
  - the pure differential angle (integrated `j_c·ω_c − j_p·ω_p`) with the fitted parent axis and
    with the parent axis that VQF-9D's two orientations imply (`R_pᵀ·R_c·j_c`, averaged).

Usage (the axes are the ones `imu-cli replay` prints for the hinge):
  .venv/bin/python scripts/knee_axis_check.py REC.csv.gz EST.csv PARENT CHILD JOINT JC JP
e.g.
  imu-cli replay ../shared/data/movella_dot_knee1.csv.gz --chain ../shared/data/movella_knee.toml \
      --out /tmp/k1.csv
  .venv/bin/python scripts/knee_axis_check.py ../shared/data/movella_dot_knee1.csv.gz /tmp/k1.csv \
      femur tibia knee 0.1196,0.9882,0.0958 0.1213,0.9834,-0.1349
Quaternions are Hamilton, scalar first, sensor -> world (ours and VQF's).
"""

import csv
import gzip
import sys

import numpy as np
from vqf import VQF


def read_csv(path):
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt") as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))
    data = np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def qmul(a, b):
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        1,
    )


def conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q, v):
    w, u = q[:, 0:1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def twist_deg(rel, axis, i0=0):
    """Twist about `axis` (child frame) of the relative rotation since row i0, wrapped."""
    d = qmul(conj(np.repeat(rel[i0 : i0 + 1], len(rel), 0)), rel)
    a = 2.0 * np.degrees(np.arctan2(d[:, 1:] @ axis, d[:, 0]))
    return (a + 180.0) % 360.0 - 180.0


def rms(x):
    return float(np.sqrt(np.nanmean(np.square(x))))


def main():
    if len(sys.argv) != 8:
        sys.exit(__doc__)
    rec, est_path, parent, child, joint = sys.argv[1:6]
    jc, jp = (np.array([float(x) for x in a.split(",")]) for a in sys.argv[6:8])
    jc, jp = jc / np.linalg.norm(jc), jp / np.linalg.norm(jp)
    d = read_csv(rec)
    t = d["t"]
    dt = float(np.median(np.diff(t)))
    vec = lambda s, q: np.ascontiguousarray(np.stack([d[f"{s}.{q}_{a}"] for a in "xyz"], 1))
    q6, q9 = {}, {}
    for s in (parent, child):
        q6[s] = VQF(dt).updateBatch(vec(s, "gyr"), vec(s, "acc"))["quat6D"]
        q9[s] = VQF(dt).updateBatch(vec(s, "gyr"), vec(s, "acc"), vec(s, "mag"))["quat9D"]
    rel6 = qmul(conj(q6[parent]), q6[child])
    rel9 = qmul(conj(q9[parent]), q9[child])
    tw6, tw9 = twist_deg(rel6, jc), twist_deg(rel9, jc)

    e = read_csv(est_path)
    n = min(len(t), len(e["t"]))
    ours = np.degrees(e[f"{joint}.angle"][:n])
    oq = {s: np.stack([e[f"{s}.quat6d_{c}"] for c in "wxyz"], 1)[:n] for s in (parent, child)}
    orel = qmul(conj(oq[parent]), oq[child])
    i0 = int(np.argmax(np.all(np.isfinite(orel), 1)))
    own6 = twist_deg(orel, jc, i0)
    print(f"{joint}.angle range {np.nanmin(ours):.1f}..{np.nanmax(ours):.1f} deg")
    print(f"RMS deg: ours - VQF-6D twist {rms(ours - tw6[:n]):.1f}, ours - VQF-9D twist "
          f"{rms(ours - tw9[:n]):.1f}, VQF-6D - VQF-9D {rms(tw6 - tw9):.1f}, "
          f"our 6D twist - VQF-6D twist {rms(own6 - tw6[:n]):.1f}")

    jp9 = rotate(rel9, np.tile(jc, (len(rel9), 1)))
    mean9 = jp9.mean(0) / np.linalg.norm(jp9.mean(0))
    off = np.degrees(np.arccos(np.clip(jp9 @ jp, -1.0, 1.0)))
    print(f"parent axis implied by VQF-9D (mean) {np.round(mean9, 3)}: fitted axis "
          f"{np.round(jp, 3)} is a median {np.median(off):.1f} deg from R_p^T R_c j_c")
    wp, wc = vec(parent, "gyr"), vec(child, "gyr")
    for name, axis in (("fitted", jp), ("VQF-9D-implied", mean9)):
        r = wc @ jc - wp @ axis
        a = np.degrees(np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(t))]))
        spans = ", ".join(f"{T} s {rms((a - tw9)[t <= t[0] + T]):.1f}" for T in (5, 10, 20))
        print(f"pure differential, {name} parent axis, RMS from VQF-9D twist over the first {spans}")


if __name__ == "__main__":
    main()
