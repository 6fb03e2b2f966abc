"""Line extraction on synthetic sonar-like scans, in the comparison format of Nguyen et al.
(IROS 2005): true-positive rate, false-positive rate, sigma of the rho/alpha errors, scans/s.

    python bench/lines.py [--json] [--scans N] [--seed S]

Scans: 722 bearings over 360 deg (0.4986 deg apart), ordered by bearing, from a sensor at the
origin of a random room with 4..8 walls, half convex, half concave (star-shaped about the sensor,
so every wall faces it; walls >= 1.5 m, neighbouring walls >= 20 deg apart, ranges 2..12 m).
Range noise: Gaussian, sigma = 1..2 % of the range (drawn per scan). Outliers: 5 % of the
bearings, range uniform in [0.2, 1.5] x the true range (spurious echoes before the wall and
ghosts beyond it).

Ground truth: the walls hit by at least ``min_points`` (LineConfig) noiseless rays (walls seen
at grazing incidence by fewer rays are not required, as in a hand-labelled scan). A detected
segment MATCHES a true wall if |d rho| <= 0.15 m, |d alpha| <= 2 deg and its mid-point projects
onto the wall (within 0.5 m of it). TP rate = true walls matched by at least one segment /
true walls; FP rate = segments matching no true wall (visible or not) / segments; "split" =
extra segments on an already matched wall (counted as neither). sigma(d rho), sigma(d alpha):
RMS over the best match of each matched wall. Speed: scans per second of the extractor alone,
on precomputed points, one core, best of 3.

Goals for split-and-merge: >= 2000 scans/s, TP >= 95 %, FP <= 5 %.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._table import emit  # noqa: E402
from onboard.perception.lines import LineConfig, ransac_lines, split_and_merge  # noqa: E402

N_BEAMS = 722
RHO_TOL = 0.15
ALPHA_TOL = math.radians(2.0)


def _convex(poly: np.ndarray) -> bool:
    d = np.roll(poly, -1, axis=0) - poly
    cr = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cr > 0) or np.all(cr < 0))


def _ok(poly: np.ndarray) -> bool:
    k = len(poly)
    e = np.roll(poly, -1, axis=0) - poly
    if np.min(np.hypot(e[:, 0], e[:, 1])) < 1.5:
        return False
    ang = np.arctan2(e[:, 1], e[:, 0])
    for i in range(k):
        d = abs((ang[(i + 1) % k] - ang[i] + math.pi) % (2 * math.pi) - math.pi)
        if min(d, math.pi - d) < math.radians(20.0):  # nearly collinear neighbours
            return False
    return True


def random_room(rng: np.random.Generator, convex: bool) -> np.ndarray:
    """(K, 2) polygon vertices, star-shaped about the origin, counter-clockwise."""
    while True:
        k = int(rng.integers(4, 9))
        th = np.sort(2 * math.pi * (np.arange(k) + rng.uniform(-0.3, 0.3, k)) / k + rng.uniform(0, 2 * math.pi))
        if convex:
            r = rng.uniform(4.0, 9.0) * rng.uniform(0.8, 1.25, k)
        else:
            r = rng.uniform(2.5, 11.0, k)
        poly = np.column_stack([r * np.cos(th), r * np.sin(th)])
        if _convex(poly) != convex or not _ok(poly):
            continue
        return poly


def cast(poly: np.ndarray, bearings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range and wall index of the first hit of each ray from the origin."""
    a = poly
    e = np.roll(poly, -1, axis=0) - poly
    ux, uy = np.cos(bearings)[:, None], np.sin(bearings)[:, None]
    den = ux * e[None, :, 1] - uy * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[None, :, 0] * e[None, :, 1] - a[None, :, 1] * e[None, :, 0]) / den
        s = (a[None, :, 0] * uy - a[None, :, 1] * ux) / den
    t = np.where((t > 1e-9) & (s >= 0) & (s <= 1) & np.isfinite(t), t, np.inf)
    j = np.argmin(t, axis=1)
    return t[np.arange(len(bearings)), j], j


def true_lines(poly: np.ndarray) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        d = q - p
        n = np.array([d[1], -d[0]]) / math.hypot(*d)
        rho = float(n @ p)
        if rho < 0:
            n, rho = -n, -rho
        out.append((rho, math.atan2(n[1], n[0]), p, q))
    return out


def make_scan(rng: np.random.Generator, convex: bool, min_points: int):
    poly = random_room(rng, convex)
    b = -math.pi + 2 * math.pi * np.arange(N_BEAMS) / N_BEAMS
    r, wall = cast(poly, b)
    rel = rng.uniform(0.01, 0.02)
    rn = r + rng.standard_normal(N_BEAMS) * rel * r
    out = rng.random(N_BEAMS) < 0.05
    rn[out] = r[out] * rng.uniform(0.2, 1.5, int(out.sum()))
    pts = np.column_stack([rn * np.cos(b), rn * np.sin(b)])
    counts = np.bincount(wall, minlength=len(poly))
    visible = [i for i in range(len(poly)) if counts[i] >= min_points]
    return pts, true_lines(poly), visible


def _err(rho, alpha, rt, at):
    da = (alpha - at + math.pi) % (2 * math.pi) - math.pi
    if abs(da) > math.pi / 2:  # same line with the normal flipped (rho ~ 0)
        rho, da = -rho, (da + 2 * math.pi) % (2 * math.pi) - math.pi
    return rho - rt, da


def evaluate(segs, truth, visible):
    matched: dict[int, tuple[float, float]] = {}
    fp = split = 0
    for s in segs:
        mid = 0.5 * (s.p1 + s.p2)
        best = None
        for i, (rt, at, p, q) in enumerate(truth):
            dr, da = _err(s.rho, s.alpha, rt, at)
            if abs(dr) > RHO_TOL or abs(da) > ALPHA_TOL:
                continue
            d = q - p
            L = math.hypot(*d)
            tt = float((mid - p) @ d) / L
            if tt < -0.5 or tt > L + 0.5:
                continue
            score = abs(dr) / RHO_TOL + abs(da) / ALPHA_TOL
            if best is None or score < best[0]:
                best = (score, i, dr, da)
        if best is None:
            fp += 1
            continue
        _, i, dr, da = best
        if i in matched:
            split += 1
            if abs(dr) / RHO_TOL + abs(da) / ALPHA_TOL < abs(matched[i][0]) / RHO_TOL + abs(matched[i][1]) / ALPHA_TOL:
                matched[i] = (dr, da)
        else:
            matched[i] = (dr, da)
    tp = sum(1 for i in visible if i in matched)
    errs = [matched[i] for i in visible if i in matched]
    return tp, len(visible), fp, len(segs), split, errs


def run(n_scans: int, seed: int, cfg: LineConfig,
        algorithms: tuple[str, ...] = ("split-and-merge", "RANSAC")) -> list[dict]:
    rng = np.random.default_rng(seed)
    scans = [make_scan(rng, i % 2 == 0, cfg.min_points) for i in range(n_scans)]
    algos = {k: v for k, v in {
        "split-and-merge": lambda p: split_and_merge(p, cfg),
        "RANSAC": lambda p, g=np.random.default_rng(seed + 1): ransac_lines(p, cfg, g),
    }.items() if k in algorithms}
    split_and_merge(scans[0][0], cfg)  # numba compile / cache load
    rows = []
    for name, fn in algos.items():
        tp = tot = fp = nseg = split = 0
        errs: list[tuple[float, float]] = []
        for pts, truth, vis in scans:
            a, b, c, d, e, f = evaluate(fn(pts), truth, vis)
            tp, tot, fp, nseg, split = tp + a, tot + b, fp + c, nseg + d, split + e
            errs += f
        sub = scans if name == "split-and-merge" else scans[: max(1, n_scans // 10)]
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for pts, _, _ in sub:
                fn(pts)
            best = min(best, time.perf_counter() - t0)
        e = np.asarray(errs) if errs else np.zeros((1, 2))
        rows.append({
            "algorithm": name,
            "scans": n_scans,
            "true walls": tot,
            "TP %": 100.0 * tp / max(tot, 1),
            "FP %": 100.0 * fp / max(nseg, 1),
            "split segs": split,
            "sigma d rho [mm]": 1000.0 * float(np.sqrt(np.mean(e[:, 0] ** 2))),
            "sigma d alpha [deg]": round(math.degrees(float(np.sqrt(np.mean(e[:, 1] ** 2)))), 3),
            "scans/s": len(sub) / best,
        })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scans", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    cfg = LineConfig()
    rows = run(a.scans, a.seed, cfg)
    notes = [f"722 points/scan, range noise 1-2 % of range, 5 % outliers; match |d rho| <= "
             f"{RHO_TOL} m, |d alpha| <= {math.degrees(ALPHA_TOL):.0f} deg; LineConfig defaults.",
             "Goals (split-and-merge): >= 2000 scans/s, TP >= 95 %, FP <= 5 %."]
    emit("Line extraction (Nguyen et al. 2005 format)", rows, a.json, notes)


if __name__ == "__main__":
    main()
