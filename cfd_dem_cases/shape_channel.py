"""Grazing travel of irregular particles along a pipe floor: do they keep hopping or come to slide,
and which virtual-wall roughness makes spheres do the same.

The impact experiment (:mod:`cfd_dem_cases.shape_rebound`) measures the scatter of one impact of a
randomly oriented, non-spinning clump: a tilt s.d. K alpha_in, which vanishes at grazing incidence.
In a long horizontal straight the particles meet the floor again and again at grazing incidence,
and after the first impacts they spin. A spinning clump rocks on its corners: its spheres strike
the wall at normal speeds the small incidence of its centre of mass does not show, so it keeps
hopping where a sphere slides. That is what a constant part S0 of the virtual-wall tilt stands for
(Sommerfeld & Huber 1999: a tilt s.d. at every impact, whatever the incidence). Here it is measured,
not chosen:

1. randomly oriented clumps of the material's sphericity (LIGGGHTS ``fix multisphere``) are launched
   at speed v and a grazing incidence onto a floor under gravity, with a ceiling one pipe diameter
   above it, and travel for ``duration_s``; every wall contact onset of each of their spheres is
   logged (``fix attrition/log``: the normal speed of a clump sphere's centre is that of its
   contact point, the rotation about the contact normal adding nothing to it);
2. spheres of the same volume travel the same way with the virtual roughness S0 + K alpha_in;
3. compared per metre travelled after the first sixth of the run (the landing transient): the wall
   contacts at normal speeds >= 0.05, 0.15 and 0.5 m/s, the mean normal speed of the contacts
   >= 0.15 m/s and the axial speed kept (:func:`travel_stats`, :func:`travel_misfit`).

A pure DEM experiment: no gas, no breakage data; same contact law as the cases.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import collision_log, dem
from .particle_shape import Clump
from .shape_rebound import CONTACT, _grid_starts

THRESHOLDS_MPS = (0.05, 0.15, 0.5)
LAUNCH_DEG = 3.0             # the first landing: the grazing incidence of a particle falling ~D/2 at 15 m/s


def _plates(x_lo: float, x_hi: float, half_width_m: float, height_m: float) -> list[np.ndarray]:
    """Floor (z = 0, segment 0) and ceiling (z = height, segment 1), two triangles each."""
    out = []
    for z in (0.0, height_m):
        a, b, c, d = (x_lo, -half_width_m, z), (x_hi, -half_width_m, z), (x_hi, half_width_m, z), (x_lo, half_width_m, z)
        out.append(np.array([[a, b, c], [a, c, d]], float))
    return out


def time_step(r_min_m: float, duration_s: float) -> tuple[float, int]:
    """15 % of the Rayleigh time of the smallest sphere (as the cases) and the steps of the run, a
    multiple of 6 (dumps at every sixth)."""
    g = CONTACT["E_p"] / (2 * (1 + CONTACT["nu_p"]))
    t_r = math.pi * r_min_m * math.sqrt(2300.0 / g) / (0.1631 * CONTACT["nu_p"] + 0.8766)
    dt = 0.15 * t_r
    return dt, 6 * math.ceil(duration_s / dt / 6)


def _channel_deck(work_dir: Path, bodies: list[str], *, d_body_m: float, rmax_m: float, dt_s: float, steps: int,
                  v_mps: float, height_m: float, half_width_m: float, integrate: bool, roughness: str) -> str:
    """The LIGGGHTS deck: walls, gravity, the bodies' lines, the log, a dump at every sixth of the run."""
    x_lo, x_hi = -0.5, 1.2 * v_mps * steps * dt_s + 0.5
    plates = _plates(x_lo, x_hi, half_width_m, height_m)
    for k, pl in enumerate(plates):
        dem._write_ascii_stl(work_dir / f"plate{k}.stl", f"plate{k}", pl)
    dem.write_wall_table(plates, work_dir / "walls.txt")
    L = 10.0 * (x_hi - x_lo)
    (work_dir / "line.txt").write_text(f"1 {2 * L:.9g}\n0 0 {2 * L:.9g} {-L:.9g} 0 0 1 0 0\n")
    c = CONTACT
    deck = [dem.deck_header((x_lo - 0.1, -half_width_m - 0.1, -0.01), (x_hi + 0.1, half_width_m + 0.1, height_m + 0.01),
                            0.25 * d_body_m, dt_s, binsize_m=2 * d_body_m),
            dem.material_block(c["E_p"], c["nu_p"], c["E_w"], c["nu_w"], c["e_pp"], c["e_pw"], c["mu_pp"],
                               c["mu_pw"], c["mur_pp"], c["mur_pw"])]
    deck += [f"fix plate{k} all mesh/surface file plate{k}.stl type {dem.WALL_TYPE}" for k in range(2)]
    deck.append("fix wall all wall/gran model hertz tangential history rolling_friction cdt mesh n_meshes 2 meshes plate0 plate1")
    deck += bodies
    deck.append(f"fix grav all gravity {dem.G_MPS2} vector 0 0 -1")
    if integrate:
        deck.append("fix integr all nve/sphere")
    deck.append(f"fix log all attrition/log prefix raw/attr walls walls.txt line line.txt pipe_radius {L:.9g} "
                f"rmax {rmax_m:.9g} start 0 residence_every 1000 gravity 0 0 {-dem.G_MPS2}" + roughness)
    deck += ["thermo_style custom step time atoms\nthermo_modify lost ignore norm no", f"thermo {steps // 6}",
             f"dump fin all custom {steps // 6} dump.*.txt id x y z vx vy vz", f"run {steps}"]
    return "\n".join(deck) + "\n"


def _run(work_dir: Path, deck: str, steps: int, n_atoms: int) -> dict:
    res = dem.run_deck(deck, work_dir)
    if res["interrupted"] is not None:
        raise res["interrupted"]
    if res["returncode"]:
        raise dem.DemRunError(f"LIGGGHTS channel run failed in {work_dir}: {res['error'] or res['stderr']}")
    # step 0 is dumped before insert/pack has placed the clumps: the sixths 1..6 are read
    dumps = [_atoms(work_dir / f"dump.{k * (steps // 6)}.txt") for k in range(1, 7)]
    if any(len(d) != n_atoms for d in dumps):
        raise dem.DemRunError(f"{work_dir}: atoms were lost (the bodies left the channel); widen it")
    ev, _, _ = collision_log.read_raw(work_dir / "raw" / "attr")
    return {"events": ev, "dumps": dumps}


def _atoms(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    i = lines.index(next(line for line in lines if line.startswith("ITEM: ATOMS")))
    a = np.loadtxt(lines[i + 1:], ndmin=2)
    return a[np.argsort(a[:, 0])]


def clump_travel(work_dir: Path, clump: Clump, v_mps: float, duration_s: float, *, n_bodies: int = 100,
                 seed: int = 1, height_m: float = 0.05, dt_s: float | None = None, rho_kgpm3: float = 2300.0) -> dict:
    """Wall contact onsets (events, formats.md section 6 raw columns) and atom dumps (id x y z vx vy vz
    at the end of every sixth of the run) of ``n_bodies`` randomly oriented clumps launched along +x at
    ``v_mps``, :data:`LAUNCH_DEG` below the horizontal, just above the floor."""
    work_dir = Path(work_dir)
    (work_dir / "raw").mkdir(parents=True, exist_ok=True)
    d_b = 2 * float(np.max(np.linalg.norm(clump.centres_m, axis=1) + clump.radii_m))
    dt_auto, _ = time_step(float(clump.radii_m.min()), duration_s)
    dt = dt_s or dt_auto
    steps = 6 * math.ceil(duration_s / dt / 6)
    spacing = 4.0 * d_b
    ps = dem.seeds(seed, 2)
    spheres = " ".join(f"{c[0]:.9g} {c[1]:.9g} {c[2]:.9g} {r:.9g}" for c, r in zip(clump.centres_m, clump.radii_m))
    a = math.radians(LAUNCH_DEG)
    lines = [f"fix pts1 all particletemplate/multisphere {ps[0]} atom_type 1 density constant {rho_kgpm3:.9g} "
             f"nspheres {clump.n_spheres} ntry 1000000 spheres {spheres} type 1",
             f"fix pdd1 all particledistribution/discrete {ps[1]} 1 pts1 1.0", "fix ms all multisphere"]
    rng = np.random.default_rng(seed)
    for b, x in enumerate(_grid_starts(n_bodies, spacing, 1.01 * d_b, rng)):
        lines.append(f"region r{b} sphere {x[0]:.9g} {x[1]:.9g} {x[2]:.9g} {0.5 * d_b:.9g} units box")
        lines.append(f"fix ins{b} all insert/pack seed {dem.seeds(seed + 10 + b, 1)[0]} distributiontemplate pdd1 "
                     f"vel constant {v_mps * math.cos(a):.9g} 0 {-v_mps * math.sin(a):.9g} orientation random "
                     f"insert_every once overlapcheck no all_in no particles_in_region 1 region r{b}")
    deck = _channel_deck(work_dir, lines, d_body_m=d_b, rmax_m=float(clump.radii_m.max()), dt_s=dt, steps=steps,
                         v_mps=v_mps, height_m=height_m, half_width_m=_half_width(n_bodies, spacing, v_mps, duration_s),
                         integrate=False, roughness="")
    out = _run(work_dir, deck, steps, n_bodies * clump.n_spheres)
    return {**out, "dt_s": dt, "duration_s": steps * dt, "n_bodies": n_bodies, "spheres_per_body": clump.n_spheres}


def _half_width(n: int, spacing_m: float, v_mps: float, duration_s: float) -> float:
    """The grid's half width plus a lateral drift of 15 deg over the run."""
    return 0.5 * math.ceil(math.sqrt(n)) * spacing_m + math.tan(math.radians(15.0)) * v_mps * duration_s + 0.05


def sphere_travel(work_dir: Path, d_m: float, v_mps: float, duration_s: float, *, roughness_deg: float,
                  roughness_relative: float, n: int = 100, seed: int = 1, height_m: float = 0.05,
                  dt_s: float | None = None, rho_kgpm3: float = 2300.0) -> dict:
    """As :func:`clump_travel` for spheres of diameter ``d_m`` on walls with the virtual roughness
    of fix attrition/log: tilt s.d. ``roughness_deg`` + ``roughness_relative`` x alpha_in."""
    work_dir = Path(work_dir)
    (work_dir / "raw").mkdir(parents=True, exist_ok=True)
    dt_auto, _ = time_step(0.5 * d_m, duration_s)
    dt = dt_s or dt_auto
    steps = 6 * math.ceil(duration_s / dt / 6)
    spacing = 4.0 * d_m
    a = math.radians(LAUNCH_DEG)
    rng = np.random.default_rng(seed)
    lines = []
    for k, x in enumerate(_grid_starts(n, spacing, 0.51 * d_m + 0.25 * d_m, rng), start=1):
        lines.append(f"create_atoms 1 single {x[0]:.12g} {x[1]:.12g} {x[2]:.12g} units box")
        lines.append(f"set atom {k} diameter {d_m:.12g} density {rho_kgpm3:.12g} "
                     f"vx {v_mps * math.cos(a):.12g} vy 0 vz {-v_mps * math.sin(a):.12g}")
    deck = _channel_deck(work_dir, lines, d_body_m=d_m, rmax_m=0.5 * d_m, dt_s=dt, steps=steps, v_mps=v_mps,
                         height_m=height_m, half_width_m=_half_width(n, spacing, v_mps, duration_s), integrate=True,
                         roughness=dem._roughness_keywords(roughness_deg, roughness_relative, seed))
    out = _run(work_dir, deck, steps, n)
    return {**out, "dt_s": dt, "duration_s": steps * dt, "n_bodies": n, "spheres_per_body": 1}


def travel_stats(run: dict) -> dict:
    """Per metre travelled by a body between the first sixth and the end of the run: wall contact
    onsets at normal speeds >= each of :data:`THRESHOLDS_MPS`, the mean normal speed of those
    >= 0.15 m/s, the ceiling's share of them; and the mean axial speed at the end over the start."""
    dumps, ev, m = run["dumps"], run["events"], run["spheres_per_body"]
    t0 = run["duration_s"] / 6.0
    com_x = [d[:, 1].reshape(-1, m).mean(axis=1) for d in dumps]
    dist_m = float(np.sum(com_x[-1] - com_x[0]))          # all bodies together
    w = ev[(ev[:, 1] == 0) & (ev[:, 0] >= t0)] if len(ev) else np.zeros((0, 16))
    vn = np.abs(w[:, 10])
    out = {f"contacts_per_m_ge_{t:g}": float(np.sum(vn >= t) / dist_m) for t in THRESHOLDS_MPS}
    sel = vn >= 0.15
    out["vn_mean_ge_0.15_mps"] = float(vn[sel].mean()) if sel.any() else 0.0
    out["ceiling_share_ge_0.15"] = float(np.mean(w[sel, 6] == 1)) if sel.any() else 0.0
    vx = [d[:, 4].reshape(-1, m).mean(axis=1).mean() for d in (dumps[0], dumps[-1])]
    out["axial_speed_kept"] = float(vx[1] / vx[0])
    out["distance_per_body_m"] = dist_m / len(com_x[0])
    return out


STAT_KEYS = ("contacts_per_m_ge_0.05", "contacts_per_m_ge_0.15", "contacts_per_m_ge_0.5", "vn_mean_ge_0.15_mps",
             "axial_speed_kept")


def travel_misfit(clump: dict, sphere: dict, floor: float = 0.05) -> float:
    """Sum over :data:`STAT_KEYS` of the squared relative misfit of the spheres' statistic against
    the clumps' (relative to max(clump value, ``floor``))."""
    return float(sum(((sphere[k] - clump[k]) / max(abs(clump[k]), floor)) ** 2 for k in STAT_KEYS))
