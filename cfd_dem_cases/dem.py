"""Particle stage of a CFD-DEM case: LIGGGHTS input deck, run, collision log conversion.

One long LIGGGHTS run (our executable ``liggghts-attrition``, see ``liggghts_ext/``) moves the
particles through the frozen gas field exported by the gas stage (formats.md section 5):

- Hertz-Mindlin contacts with rolling friction (``pair gran model hertz tangential history
  rolling_friction cdt`` and ``fix wall/gran`` on one STL mesh per layout segment), material
  values from the material TOML; Young's moduli may be softened (divided by
  ``DemSettings.softening``) for a larger time step.
- gas forces by ``fix gas/drag`` (Haider-Levenspiel drag with sphericity, discrete random
  walk dispersion from k and epsilon, optional pressure gradient force), gravity by ``fix
  gravity``;
- a continuous feed at the inlet (``fix insert/stream`` through a planar inlet face) with the
  layout's solids mass flow times ``feed_fraction`` and its PSD; particles that pass the
  outlet leave the box and are counted;
- ``fix attrition/log`` logs every contact onset after ``log_start_s`` and the segment
  residence of every particle, counts inserted / left particles and stops the run with a
  clear message if a particle escapes through the wall (partial log, ``complete: false``);
- the drag impulse per coupling slice gives ``slice_forces.json``; with
  ``dem.two_way_coupling`` the gas is re-solved with these sources and the DEM run repeated
  (frozen-field passes, :func:`run_particles`).

Numerics that matter for speed: neighbour bins of D/5 (LIGGGHTS' default bins make the mesh
neighbour lists 20x slower on a long line), softening (``dem.extra.softening``: dt grows
with its square root; E/10 changes the bend impact statistics by less than the sampling
noise, E/100 by ~10 %, see tests/cfd_dem_cases/test_dem_softening.py).

Public API: :class:`DemSettings`, :func:`run_particles`, :func:`write_uniform_gas_field`,
:func:`write_analytic_gas_field`, :func:`liggghts_executable`, :func:`run_deck`.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from predictor.interrupts import Interrupted
from predictor.validation import InputError

from . import collision_log, processes, timestep

EXT_DIR = Path(__file__).resolve().parent / "liggghts_ext"
EXECUTABLE = EXT_DIR / "build" / "liggghts-attrition"
G_MPS2 = 9.81
GAS_FIELD_FORMAT_VERSION = 1
WALL_TYPE = 2          # LIGGGHTS atom type of the walls (particles are type 1)


class DemRunError(RuntimeError):
    """The LIGGGHTS run failed (crash or lost particle); partial logs are kept, marked incomplete."""


@dataclass(frozen=True)
class DemSettings:
    """DEM numerics of one particle run (the case loader builds it, see :meth:`from_case`)."""

    dt_s: float | None = None           # None: 15 % of the Rayleigh limit (refused above 20 %)
    duration_s: float = 1.0             # simulated time
    log_start_s: float = 0.2            # collisions are logged from here on (steady state)
    softening: float = 1.0              # Young's moduli (particle and wall) divided by this
    drag_every: int = 0                 # gas force update interval in steps; 0 = automatic
    feed_fraction: float = 1.0          # fraction of the layout solids mass flow inserted
    seed: int = 1
    feed_velocity_fraction: float = 0.5  # insertion velocity / inlet gas velocity (along the pipe)
    dispersion: bool = True             # turbulent dispersion (discrete random walk)
    pressure_gradient: bool = False     # pressure gradient force -V_p grad p
    dump_interval_s: float = 0.05       # VTK particle dumps
    max_particles: int | None = None    # stop inserting after this many
    n_procs: int = 1
    residence_every: int = 10           # steps between centreline locations of the particles
    skin_fraction: float = 0.5          # neighbour skin / largest particle diameter
    sub_diameters: int = 3              # diameters per PSD class (equal mass shares)
    coupling_passes: int = 2            # DEM runs with case.dem.two_way_coupling (gas re-solved between)
    gas_drag: bool = True               # False: no fix gas/drag (gravity and feed velocity only: plain DEM)
    log_collisions: bool = True         # False: no fix attrition/log (no logs; counts from the thermo output)
    wall_roughness_deg: float = 0.0     # virtual-wall roughness: s.d. of the wall tilt at each wall impact (0: smooth)
    # the particle shape's share of it: + K x incidence angle (workflows/shape_roughness.py measures K)
    wall_roughness_relative: float = 0.0

    @classmethod
    def from_case(cls, case) -> "DemSettings":
        """Settings from a :class:`cfd_dem_cases.case.Case` (``dem`` table, ``dem.extra`` keys
        ``softening``, ``drag_every``, ``feed_velocity_fraction``, ``dispersion``,
        ``pressure_gradient``, ``dump_interval_s``, ``residence_every``, ``skin_fraction``,
        ``sub_diameters``, ``n_procs``, ``coupling_passes``, ``gas_drag``, ``log_collisions``,
        ``wall_roughness_deg``, ``wall_roughness_relative``)."""
        d = case.dem
        extra = dict(getattr(d, "extra", {}) or {})
        src = str(getattr(case, "path", "<case>"))
        kw: dict[str, Any] = {}
        for key, typ in (("softening", float), ("drag_every", int), ("feed_velocity_fraction", float),
                         ("dispersion", bool), ("pressure_gradient", bool), ("dump_interval_s", float),
                         ("residence_every", int), ("skin_fraction", float), ("sub_diameters", int),
                         ("n_procs", int), ("coupling_passes", int), ("gas_drag", bool),
                         ("log_collisions", bool), ("wall_roughness_deg", float),
                         ("wall_roughness_relative", float)):
            if key in extra:
                v = extra.pop(key)
                if typ is bool and not isinstance(v, bool) or typ is not bool and (
                        isinstance(v, bool) or not isinstance(v, (int, float))):
                    raise InputError(src, f"dem.extra.{key}", v, f"must be of type {typ.__name__}")
                kw[key] = typ(v)
        if extra:
            k = sorted(extra)[0]
            raise InputError(src, f"dem.extra.{k}", extra[k], "unknown DEM option")
        s = cls(dt_s=d.timestep_s, duration_s=d.duration_s, log_start_s=d.log_start_s,
                feed_fraction=getattr(case, "feed_fraction", 1.0), seed=d.seed,
                max_particles=d.max_particles, **kw)
        s.validate(src)
        return s

    def validate(self, source: str = "<dem settings>") -> None:
        def bad(name, allowed):
            raise InputError(source, f"dem.{name}", getattr(self, name), allowed)
        if not (self.duration_s > 0):
            bad("duration_s", "must be > 0 s")
        if not (0 <= self.log_start_s < self.duration_s):
            bad("log_start_s", f"must be in [0, duration_s = {self.duration_s:g} s)")
        if not (self.softening >= 1.0):
            bad("softening", "must be >= 1 (Young's moduli are divided by it)")
        if self.drag_every < 0:
            bad("drag_every", "must be >= 0 (0: automatic)")
        if not (0 < self.feed_fraction <= 1):
            bad("feed_fraction", "must be in (0, 1]")
        if not (0 < self.feed_velocity_fraction <= 1.5):
            bad("feed_velocity_fraction", "must be in (0, 1.5]")
        if self.n_procs < 1:
            bad("n_procs", "must be >= 1")
        if self.sub_diameters < 1:
            bad("sub_diameters", "must be >= 1")
        if self.coupling_passes < 1:
            bad("coupling_passes", "must be >= 1")
        for name in ("gas_drag", "log_collisions"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "must be true or false")
        if not (0.0 <= self.wall_roughness_deg <= 30.0):
            bad("wall_roughness_deg", "must be in [0, 30] deg (standard deviation of the virtual wall tilt)")
        if self.wall_roughness_deg > 0.0 and not self.log_collisions:
            bad("wall_roughness_deg", "needs log_collisions = true (fix attrition/log applies the roughness)")
        if not (0.0 <= self.wall_roughness_relative <= 2.0):
            bad("wall_roughness_relative", "must be in [0, 2] (wall tilt s.d. per unit incidence angle)")
        if self.wall_roughness_relative > 0.0 and not self.log_collisions:
            bad("wall_roughness_relative", "needs log_collisions = true (fix attrition/log applies the roughness)")


# --------------------------------------------------------------------------- executable
def liggghts_executable() -> Path:
    """Path of ``liggghts-attrition``; builds it (``liggghts_ext/build.sh``) if missing."""
    if not EXECUTABLE.is_file():
        subprocess.run(["bash", str(EXT_DIR / "build.sh")], check=True, capture_output=True, text=True)
    if not EXECUTABLE.is_file():
        raise DemRunError(f"LIGGGHTS extension not built: run `make setup` ({EXECUTABLE} missing)")
    return EXECUTABLE


def run_deck(deck: str, work_dir: Path, *, n_procs: int = 1, progress: bool = False,
             total_steps: int | None = None, name: str = "in.liggghts") -> dict:
    """Write ``deck`` to ``work_dir/name`` and run it; returns return code, wall time and the
    LIGGGHTS log path. Does not raise on a failed run (the caller reads the fix status)."""
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    (work_dir / name).write_text(deck)
    exe = liggghts_executable()
    log = work_dir / "log.liggghts"
    # screen output goes to screen.txt, line buffered (stdbuf): LIGGGHTS aborts on errors
    # without flushing its log, so the error message would otherwise be lost
    # (`-screen none` crashes the STL reader)
    cmd = [str(exe), "-in", name, "-log", log.name]
    if shutil.which("stdbuf"):
        cmd = ["stdbuf", "-oL", "-eL"] + cmd
    if n_procs > 1:
        cmd = ["mpirun", "--allow-run-as-root", "-np", str(n_procs)] + cmd
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total_steps, desc="LIGGGHTS", unit="step", unit_scale=True, file=sys.stderr,
                   mininterval=2.0)
    interrupted = None
    with open(work_dir / "stderr.txt", "w") as err, open(work_dir / "screen.txt", "w") as scr:
        proc = processes.start(cmd, cwd=work_dir, stdout=scr, stderr=err)
        try:
            _follow(proc, log, work_dir, bar)
        except Interrupted as exc:       # stop LIGGGHTS (every rank), keep what it logged
            processes.stop(proc)
            interrupted = exc
        except BaseException:
            processes.stop(proc)
            raise
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    return {"returncode": proc.returncode, "wall_time_s": wall, "log": log,
            "error": liggghts_error(log) if proc.returncode else "",
            "stderr": (work_dir / "stderr.txt").read_text()[-2000:], "interrupted": interrupted}


def _follow(proc, log: Path, work_dir: Path, bar) -> None:
    """Wait for the LIGGGHTS process, updating the progress bar from its log."""
    last = 0.0
    while proc.poll() is None:
        time.sleep(0.5)
        if bar is not None and time.perf_counter() - last > 2.0:
            last = time.perf_counter()
            state = _last_thermo_state(log)
            if state is not None:
                step, t_sim, atoms = state
                bar.update(max(0, step - bar.n))
                bar.set_postfix_str(f"t = {t_sim:.3f} s, particles {atoms}, events {_events_logged(work_dir)}",
                                    refresh=False)


def _last_thermo_state(log: Path) -> tuple[int, float, int] | None:
    """(step, simulated time s, particles) of the last thermo line (``step time atoms ...``)."""
    try:
        lines = log.read_text(errors="replace").splitlines()[-20:]
    except OSError:
        return None
    for line in reversed(lines):
        parts = line.split()
        if len(parts) >= 3 and parts[0].isdigit():
            try:
                return int(parts[0]), float(parts[1]), int(float(parts[2]))
            except ValueError:
                continue
    return None


def _time_reached(screen: Path, dt_s: float) -> float:
    """Simulated time a stopped run reached: the last step LIGGGHTS reported on its (line-buffered)
    screen output, in a thermo line or an insertion message, times the DEM step."""
    try:
        text = screen.read_text(errors="replace")
    except OSError:
        return 0.0
    steps = [int(m) for m in re.findall(r"at step (\d+)", text)]
    steps += [int(line.split()[0]) for line in text.splitlines() if line.split()[:1] and line.split()[0].isdigit()]
    return max(steps, default=0) * float(dt_s)


def _events_logged(work_dir: Path) -> int:
    """Collision events written so far by fix attrition/log (all ranks; raw records of doubles)."""
    width = len(collision_log.EVENT_FIELDS) * 8
    return sum(f.stat().st_size // width for f in (Path(work_dir) / "raw").glob("*.events.*.bin"))


def liggghts_error(log: Path) -> str:
    """The first ERROR line of a LIGGGHTS run (screen.txt or log; empty if none)."""
    for f in (Path(log).parent / "screen.txt", Path(log)):
        try:
            for line in f.read_text(errors="replace").splitlines():
                if line.startswith("ERROR"):
                    return line.strip()
        except OSError:
            pass
    return ""


# --------------------------------------------------------------------------- deck pieces
def _roughness_keywords(roughness_deg: float, relative: float, seed: int) -> str:
    """The fix attrition/log keywords of the virtual-wall roughness (none for a smooth wall)."""
    if roughness_deg <= 0.0 and relative <= 0.0:
        return ""
    return (f" roughness_deg {roughness_deg:.9g}" + (f" roughness_relative {relative:.9g}" if relative > 0.0 else "")
            + f" roughness_seed {int(seed)}")


def _primes_above(n: int, count: int) -> list[int]:
    out, k = [], n + 1
    while len(out) < count:
        if k > 1 and all(k % p for p in range(2, int(k ** 0.5) + 1)):
            out.append(k)
        k += 1
    return out


def seeds(seed: int, count: int) -> list[int]:
    """Distinct primes > 10000 derived from ``seed`` (LIGGGHTS wants prime seeds)."""
    return _primes_above(10007 + 7919 * (int(seed) % 1000), count)


def material_block(E_p: float, nu_p: float, E_w: float, nu_w: float, e_pp: float, e_pw: float,
                   mu_pp: float, mu_pw: float, mur_pp: float, mur_pw: float) -> str:
    """LIGGGHTS property/global lines for particle type 1 and wall type 2 (Hertz-Mindlin,
    rolling friction cdt) and the granular pair style."""
    hard = "hard_particles yes\n" if max(E_p, E_w) > 1e9 else ""
    return (f"{hard}"
            f"fix m1 all property/global youngsModulus peratomtype {E_p:.9g} {E_w:.9g}\n"
            f"fix m2 all property/global poissonsRatio peratomtype {nu_p:.9g} {nu_w:.9g}\n"
            f"fix m3 all property/global coefficientRestitution peratomtypepair 2 {e_pp:.9g} {e_pw:.9g} {e_pw:.9g} {e_pw:.9g}\n"
            f"fix m4 all property/global coefficientFriction peratomtypepair 2 {mu_pp:.9g} {mu_pw:.9g} {mu_pw:.9g} {mu_pw:.9g}\n"
            f"fix m5 all property/global coefficientRollingFriction peratomtypepair 2 {mur_pp:.9g} {mur_pw:.9g} {mur_pw:.9g} {mur_pw:.9g}\n"
            "pair_style gran model hertz tangential history rolling_friction cdt\n"
            "pair_coeff * *\n")


def material_block_from(material, softening: float = 1.0) -> str:
    """:func:`material_block` from a :class:`predictor.material.Material`."""
    m, w, c = material, material.wall, material.dem
    return material_block(m.youngs_modulus_Pa / softening, m.poisson_ratio, w.youngs_modulus_Pa / softening,
                          w.poisson_ratio, c.restitution_pp, c.restitution_pw, c.friction_pp, c.friction_pw,
                          c.rolling_friction_pp, c.rolling_friction_pw)


def deck_header(box_lo, box_hi, skin_m: float, dt_s: float, binsize_m: float | None = None) -> str:
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    bins = f" binsize {binsize_m:.9g}" if binsize_m else ""
    return ("atom_style granular\natom_modify map array sort 0 0.0\nboundary f f f\nnewton off\n"
            "communicate single vel yes\nunits si\n"
            f"region domain block {lo[0]:.9g} {hi[0]:.9g} {lo[1]:.9g} {hi[1]:.9g} {lo[2]:.9g} {hi[2]:.9g} units box\n"
            f"create_box 2 domain\nneighbor {skin_m:.9g} bin\nneigh_modify delay 0{bins}\n"
            f"timestep {dt_s:.9g}\n")


def write_line_table(centreline, path: Path) -> None:
    """Centreline table for ``fix attrition/log`` (one line per segment)."""
    lines = [f"{len(centreline.segments)} {centreline.length_m:.15g}"]
    for g in centreline.segments:
        if g.kind == "straight":
            vals = [0, g.s_start_m, g.s_end_m, *g.start_m, *g.t_start]
        else:
            e1 = -np.asarray(g.normal, float)  # from the centre to the bend start
            vals = [1, g.s_start_m, g.s_end_m, *g.centre_m, *e1, *g.t_start, g.radius_m, g.deflection_rad]
        lines.append(" ".join(f"{v:.15g}" for v in vals))
    path.write_text("\n".join(lines) + "\n")


def write_wall_table(tris_per_segment: list[np.ndarray], path: Path) -> None:
    """Triangle table for ``fix attrition/log``: the segment index of each wall triangle."""
    rows = []
    for k, tris in enumerate(tris_per_segment):
        t = np.asarray(tris, float).reshape(-1, 9)
        rows.append(np.column_stack([np.full(len(t), k), t]))
    allrows = np.concatenate(rows)
    with open(path, "w") as fh:
        fh.write(f"{len(allrows)} {len(tris_per_segment)}\n")
        np.savetxt(fh, allrows, fmt=["%d"] + ["%.15g"] * 9)


def read_stl_any(path: Path) -> np.ndarray:
    """Triangles (n, 3, 3) of an ASCII or binary STL file (meshio, :func:`cfd_dem_cases.geometry.read_stl`)."""
    from .geometry import read_stl

    return read_stl(path)


def _write_ascii_stl(path: Path, name: str, tris: np.ndarray) -> None:
    """ASCII STL (meshio, :func:`cfd_dem_cases.geometry.write_stl`): LIGGGHTS reads ASCII."""
    from .geometry import write_stl

    write_stl(path, name, tris)


def _pipe_wall_triangles(centreline, diameter_m: float, segment: int, n_phi: int = 24,
                         bend_step_deg: float = 7.5, ds_m: float | None = None) -> np.ndarray:
    """Private test helper: faceted pipe wall of one segment (the production STLs come from
    :mod:`cfd_dem_cases.geometry`). Vertices lie on the pipe radius."""
    g = centreline.segments[segment]
    if g.kind == "bend":
        n = max(2, int(math.ceil(math.degrees(g.deflection_rad) / bend_step_deg)))
    else:
        n = 1 if ds_m is None else max(1, int(math.ceil(g.length_m / ds_m)))
    s = np.linspace(g.s_start_m, g.s_end_m, n + 1)
    s = np.clip(s, 0.0, centreline.length_m)
    t, n1, n2 = centreline.frame(s)
    c = centreline.point(s)
    phi = 2 * np.pi * (np.arange(n_phi) + 0.5) / n_phi
    R = diameter_m / 2
    p = c[:, None, :] + R * (np.cos(phi)[None, :, None] * n1[:, None, :] + np.sin(phi)[None, :, None] * n2[:, None, :])
    a, b = p[:-1], np.roll(p[:-1], -1, axis=1)
    cc, d = p[1:], np.roll(p[1:], -1, axis=1)
    return np.concatenate([np.stack([a, d, b], axis=-2).reshape(-1, 3, 3),
                           np.stack([a, cc, d], axis=-2).reshape(-1, 3, 3)])


def _write_pipe_wall_stls(centreline, diameter_m: float, out_dir: Path, n_phi: int = 24) -> list[Path]:
    """Private test helper: one ASCII STL per segment (``wall_<index>.stl``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for g in centreline.segments:
        p = out_dir / f"wall_{g.index}.stl"
        _write_ascii_stl(p, f"wall_{g.index}", _pipe_wall_triangles(centreline, diameter_m, g.index, n_phi))
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- gas field
def write_gas_npz(path: Path, centres: np.ndarray, volumes: np.ndarray, U: np.ndarray, k: np.ndarray,
                  eps: np.ndarray, p: np.ndarray, segment_index: np.ndarray, arc_length: np.ndarray,
                  rho: float, mu: float, meta: dict) -> None:
    """Gas field NPZ in the format of formats.md section 5."""
    np.savez(path, format_version=np.array(GAS_FIELD_FORMAT_VERSION), cell_centres_m=centres,
             cell_volumes_m3=volumes, U_mps=U, k_m2ps2=k, epsilon_m2ps3=eps, p_Pa=p,
             segment_index=segment_index.astype(np.int32), arc_length_m=arc_length,
             rho_kgpm3=np.array(float(rho)), mu_Pas=np.array(float(mu)), meta_json=np.array(json.dumps(meta)))


def write_uniform_gas_field(path: Path, box_lo, box_hi, U_mps, rho_kgpm3: float, mu_Pas: float,
                            k_m2ps2: float = 0.0, epsilon_m2ps3: float = 1.0, n: int = 6,
                            grad_p_Papm=(0.0, 0.0, 0.0)) -> Path:
    """Uniform gas field (n^3 cells over a box) in the NPZ format, for tests; the pressure
    may vary linearly (``grad_p_Papm``)."""
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    axes = [lo[d] + (np.arange(n) + 0.5) * (hi[d] - lo[d]) / n for d in range(3)]
    c = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    N = len(c)
    write_gas_npz(Path(path), c, np.full(N, np.prod(hi - lo) / N), np.tile(np.asarray(U_mps, float), (N, 1)),
                  np.full(N, k_m2ps2), np.full(N, epsilon_m2ps3), c @ np.asarray(grad_p_Papm, float),
                  np.zeros(N, np.int32),
                  np.zeros(N), rho_kgpm3, mu_Pas, {"synthetic": True, "kind": "uniform"})
    return Path(path)


def write_analytic_gas_field(path: Path, centreline, diameter_m: float, u_mps: float, rho_kgpm3: float,
                             mu_Pas: float, intensity: float = 0.05, ds_m: float = 0.01,
                             n_r: int = 4, n_phi: int = 12, dp_dx_Papm: float = 0.0) -> Path:
    """Analytic pipe gas field in the NPZ format, until the gas stage provides one: plug
    flow u along the local centreline tangent, k = 1.5 (I u)^2, epsilon = C_mu^0.75 k^1.5 /
    (0.07 D) (inlet conditions of the gas stage), optional linear pressure drop."""
    s, _ = centreline.sample(ds_m)
    sc = 0.5 * (s[1:] + s[:-1])
    t, n1, n2 = centreline.frame(sc)
    c0 = centreline.point(sc)
    R = diameter_m / 2
    rr = (np.arange(n_r) + 0.5) / n_r * R
    ph = 2 * np.pi * np.arange(n_phi) / n_phi
    pts, tan, arc = [], [], []
    for i in range(len(sc)):
        for r in rr:
            for p in ph:
                pts.append(c0[i] + r * (np.cos(p) * n1[i] + np.sin(p) * n2[i]))
                tan.append(t[i])
                arc.append(sc[i])
    pts, tan, arc = np.array(pts), np.array(tan), np.array(arc)
    N = len(pts)
    k = 1.5 * (intensity * u_mps) ** 2
    eps = 0.09 ** 0.75 * k ** 1.5 / (0.07 * diameter_m)
    vol = np.full(N, math.pi * R * R * ds_m / (n_r * n_phi))
    write_gas_npz(Path(path), pts, vol, u_mps * tan, np.full(N, k), np.full(N, eps),
                  -dp_dx_Papm * arc, centreline.segment_index(arc), arc, rho_kgpm3, mu_Pas,
                  {"synthetic": True, "kind": "analytic plug flow", "u_mps": u_mps, "intensity": intensity})
    return Path(path)


def load_gas_npz(path: Path) -> dict:
    """Read and check a gas field NPZ (formats.md section 5)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(str(path), "<file>", str(path), "gas field file does not exist (run `cfd-dem gas` first)")
    try:
        z = np.load(path, allow_pickle=False)
        if not hasattr(z, "files"):           # a .npy array, not an archive of named arrays
            raise InputError(str(path), "<file>", str(path), "is a single array, not a gas field NPZ; rerun `cfd-dem gas`")
        with z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(str(path), "<file>", str(path),
                         f"is not a readable gas field NPZ ({exc.__class__.__name__}); rerun `cfd-dem gas`") from None
    try:
        ver = int(d.get("format_version", -1))
    except (TypeError, ValueError):
        ver = -1
    if ver != GAS_FIELD_FORMAT_VERSION:
        raise InputError(str(path), "format_version", ver, f"supported versions: {GAS_FIELD_FORMAT_VERSION}")
    for key in ("cell_centres_m", "U_mps", "k_m2ps2", "epsilon_m2ps3", "p_Pa", "rho_kgpm3", "mu_Pas"):
        if key not in d:
            raise InputError(str(path), key, None, "missing array (see docs/formats.md section 5)")
    n = len(d["cell_centres_m"])
    if d["U_mps"].shape != (n, 3) or d["k_m2ps2"].shape != (n,):
        raise InputError(str(path), "U_mps", d["U_mps"].shape, f"must have shape ({n}, 3)")
    return d


def pressure_gradient(centres: np.ndarray, p: np.ndarray, k: int = 12) -> np.ndarray:
    """Cell pressure gradients by least squares over the k nearest cell centres."""
    from scipy.spatial import cKDTree

    tree = cKDTree(centres)
    k = min(k, len(centres))
    _, idx = tree.query(centres, k=k)
    dx = centres[idx] - centres[:, None, :]
    dp = p[idx] - p[:, None]
    # batched normal equations (dx^T dx) g = dx^T dp, lightly regularised for flat stencils
    ata = np.einsum("nki,nkj->nij", dx, dx)
    atb = np.einsum("nki,nk->ni", dx, dp)
    ata += np.eye(3)[None] * (1e-12 * np.trace(ata, axis1=1, axis2=2)[:, None, None] + 1e-300)
    return np.linalg.solve(ata, atb[..., None])[..., 0]


def write_gas_binary(gas: dict, path: Path, with_gradient: bool, slice_index: np.ndarray | None = None) -> None:
    """Gas field for ``fix gas/drag``: int64 n, then float64 centres, U, k, epsilon, grad p
    and the coupling slice of each cell (-1: none)."""
    c = np.ascontiguousarray(gas["cell_centres_m"], float)
    grad = pressure_gradient(c, np.asarray(gas["p_Pa"], float)) if with_gradient else np.zeros_like(c)
    sl = np.full(len(c), -1.0) if slice_index is None else np.asarray(slice_index, float)
    with open(path, "wb") as fh:
        np.array([len(c)], "<i8").tofile(fh)
        for a in (c, gas["U_mps"], gas["k_m2ps2"], gas["epsilon_m2ps3"], grad, sl):
            np.ascontiguousarray(a, "<f8").tofile(fh)


def coupling_slices(gas: dict, gas_field_npz: Path) -> tuple[list | None, np.ndarray | None]:
    """Coupling slices of the gas stage (``openfoam/slices.json`` next to the NPZ: arc-length
    ranges of the cellZones ``slice_NNN``) and the slice index of every cell from its arc
    length; (None, None) if the gas stage wrote no slices."""
    f = Path(gas_field_npz).parent / "openfoam" / "slices.json"
    if not f.is_file() or "arc_length_m" not in gas:
        return None, None
    ranges = json.loads(f.read_text()).get("slice_s_m")
    if not ranges:
        return None, None
    edges = np.array([r[0] for r in ranges] + [ranges[-1][1]], float)
    idx = np.searchsorted(edges, np.asarray(gas["arc_length_m"], float), side="right") - 1
    return ranges, np.clip(idx, 0, len(ranges) - 1)


# --------------------------------------------------------------------------- physics helpers
def drag_update_interval(d_min_m: float, rho_p: float, rho_g: float, mu: float, sphericity: float,
                         slip_mps: float, cell_m: float, u_mps: float, dt_s: float, cap: int = 50) -> int:
    """Steps between gas force updates: N dt <= 1 % of the particle relaxation time and the
    particle moves at most 1/10 of a cell in N dt (capped at ``cap``)."""
    from predictor.drag import relaxation_time_s

    tau = float(relaxation_time_s(d_min_m, max(slip_mps, 1e-3), rho_p, rho_g, mu, sphericity))
    t_hold = min(0.01 * tau, 0.1 * cell_m / max(u_mps, 1e-6))
    return int(max(1, min(cap, math.floor(t_hold / dt_s))))


def psd_templates(edges_m, mass_fractions, n_sub: int) -> list[tuple[float, float]]:
    """(diameter, mass fraction) of the inserted templates: ``n_sub`` diameters per PSD class at
    the centres of equal sub-intervals, each with an equal share of the class mass."""
    out = []
    for lo, hi, w in zip(edges_m[:-1], edges_m[1:], mass_fractions):
        if w <= 0:
            continue
        for j in range(n_sub):
            out.append((lo + (j + 0.5) * (hi - lo) / n_sub, w / n_sub))
    tot = sum(w for _, w in out)
    return [(d, w / tot) for d, w in out]


def _disc(centre, t, n1, n2, radius, n_side=24) -> np.ndarray:
    """Planar polygon (triangle fan) normal to t."""
    ang = 2 * np.pi * np.arange(n_side) / n_side
    ring = centre + radius * (np.cos(ang)[:, None] * n1 + np.sin(ang)[:, None] * n2)
    return np.stack([np.repeat(centre[None], n_side, 0), ring, np.roll(ring, -1, 0)], axis=1)


# --------------------------------------------------------------------------- main entry
def _material_of(case):
    mat = getattr(case, "material", None)
    if mat is not None and hasattr(mat, "youngs_modulus_Pa"):
        return mat
    from predictor.material import load_material

    path = getattr(case, "material_path", None)
    if path is None:
        raise InputError(str(getattr(case, "path", "<case>")), "material", None,
                         "the DEM run needs a material file (case or layout 'material')")
    return load_material(path)


def case_time_step(case, settings: DemSettings | None = None) -> tuple[float, dict, dict]:
    """DEM time step of a case and its limits: (dt_s, limits, check). The default step is 75 %
    of the safe limit (20 % of the Rayleigh time of the smallest particle); a requested step
    above the limit raises InputError (exit 2), so `cfd-dem run` can refuse it before the gas
    solve starts."""
    s = settings or DemSettings.from_case(case)
    src = str(getattr(case, "path", "<case>"))
    mat = _material_of(case)
    d_min = float(case.layout.solids.psd.edges_m[0])
    E_p, E_w = mat.youngs_modulus_Pa / s.softening, mat.wall.youngs_modulus_Pa / s.softening
    limits = timestep.time_step_limits(d_min, mat.density_kgpm3, E_p, mat.poisson_ratio, E_w,
                                       mat.wall.poisson_ratio, 1.5 * float(case.u_gas_mps))
    dt = s.dt_s if s.dt_s is not None else 0.75 * limits["dt_max_s"]
    return dt, limits, timestep.check_time_step(dt, limits, src, "dem.timestep_s")


def _input_files(case, gas_field_npz) -> dict[str, Path]:
    """The files a particle run depends on, for the provenance hashes: the gas field, the case and
    layout TOMLs and the material TOML (restitution, friction and stiffness for LIGGGHTS)."""
    files = {"gas_field.npz": Path(gas_field_npz)}
    for key, attr in (("case.toml", "path"), ("layout.toml", "layout_path"), ("material.toml", "material_path")):
        p = getattr(case, attr, None)
        if p is not None and Path(p).is_file():
            files[key] = Path(p)
    return files


def run_particles(case, gas_field_npz: Path, wall_stls: list[Path], out_dir: Path, *,
                  progress: bool = True, settings: DemSettings | None = None) -> dict:
    """Particle stage; with ``case.dem.two_way_coupling`` a frozen-field (Picard) iteration:
    DEM run -> mean drag per coupling slice -> gas re-solved with these momentum sources
    (:func:`cfd_dem_cases.gas.resolve_with_sources`) -> DEM run again on the new field,
    ``DemSettings.coupling_passes`` DEM runs in all; the summary of the last run is returned
    with the pressure drop of every pass. See :func:`_run_particles_once` for the outputs."""
    s = settings or DemSettings.from_case(case)
    choice = choose_coupling(case, s)
    two_way = choice["two_way"]
    if two_way and s.coupling_passes > 1 and not (Path(gas_field_npz).parent / "openfoam" / "slices.json").is_file():
        raise InputError(str(getattr(case, "path", "<case>")), "dem.two_way_coupling", True,
                         f"needs the gas stage's OpenFOAM case with coupling slices (openfoam/slices.json) "
                         f"next to {gas_field_npz}")
    summary = _run_particles_once(case, gas_field_npz, wall_stls, out_dir, progress=progress, settings=s)
    summary["coupling_choice"] = choice
    if not two_way:
        _update_meta_summary(out_dir, summary)
        return summary
    from .gas import resolve_with_sources

    gas_field_npz = Path(gas_field_npz)
    foam_dir = gas_field_npz.parent / "openfoam"
    history = []
    for k in range(1, s.coupling_passes):
        forces = summary.get("slice_forces_on_gas_N")
        if forces is None or not foam_dir.is_dir():
            raise InputError(str(getattr(case, "path", "<case>")), "dem.two_way_coupling", True,
                             f"needs the gas stage's OpenFOAM case with coupling slices next to {gas_field_npz}")
        new_npz = gas_field_npz.parent / f"gas_field_coupled_{k}.npz"
        res = resolve_with_sources(foam_dir, np.asarray(forces), case=case, progress=progress, npz_path=new_npz)
        history.append({"pass": k, "pressure_drop_Pa": res.pressure_drop_Pa, "converged": res.converged,
                        "gas_field": new_npz.name, "slice_forces_on_gas_N": forces})
        summary = _run_particles_once(case, new_npz, wall_stls, out_dir, progress=progress, settings=s)
    summary["coupling"] = f"two-way, {s.coupling_passes} frozen-field passes (gas re-solved with slice sources)"
    summary["coupling_history"] = history
    summary["coupling_choice"] = choice
    _update_meta_summary(out_dir, summary)
    return summary


def _update_meta_summary(out_dir: Path, summary: dict) -> None:
    from predictor.provenance import write_json_atomic

    meta_file = Path(out_dir) / "dem_meta.json"
    meta = json.loads(meta_file.read_text())
    meta["summary"] = summary
    write_json_atomic(meta_file, meta)


MOMENTUM_COUPLING_THRESHOLD = 0.1


def choose_coupling(case, settings: DemSettings | None = None) -> dict:
    """One-way or two-way coupling, from the momentum coupling parameter
    Pi_mom = Z / (1 + St) (Crowe, Sommerfeld & Tsuji, Multiphase Flows with Droplets and Particles, ch. 1):
    Z = inserted solids / gas mass flow (loading), St = tau_p / tau_f with tau_p the finite-Re
    relaxation time of the mass-median particle at a slip of the gas velocity and tau_f = D / u_g.
    Below 0.1 the particles change the gas momentum by under ~10 %: one-way (the cheaper model)
    is the default; above it, two-way. ``dem.two_way_coupling = true/false`` overrides."""
    from predictor.drag import relaxation_time_s

    s = settings or DemSettings.from_case(case)
    mat = _material_of(case)
    lay = case.layout
    u = float(case.u_gas_mps)
    D = float(lay.pipe.diameter_m)
    rho_g = float(case.rho_gas_kgpm3)
    gas_kgps = rho_g * u * math.pi * D ** 2 / 4.0
    Z = s.feed_fraction * lay.solids.mass_flow_kgps / gas_kgps
    w = np.asarray(lay.solids.psd.mass_fractions, float)
    mid = np.asarray(lay.solids.psd.mid_m, float)
    d50 = float(mid[np.searchsorted(np.cumsum(w), 0.5)])
    tau_p = float(relaxation_time_s(d50, u, mat.density_kgpm3, rho_g, float(case.mu_gas_Pas), mat.sphericity))
    St = tau_p / (D / u)
    pi_mom = Z / (1.0 + St)
    requested = getattr(getattr(case, "dem", None), "two_way_coupling", "auto")
    if isinstance(requested, bool):
        two_way = requested
        reason = f"set in the case file (dem.two_way_coupling = {str(requested).lower()})"
    else:
        two_way = pi_mom > MOMENTUM_COUPLING_THRESHOLD
        reason = (f"momentum coupling parameter Z/(1+St) = {pi_mom:.3g} "
                  f"{'above' if two_way else 'below'} {MOMENTUM_COUPLING_THRESHOLD:g} "
                  f"(loading Z = {Z:.3g}, Stokes number St = {St:.3g})")
    return {"two_way": bool(two_way), "reason": reason, "loading_ratio": Z, "stokes_number": St,
            "momentum_coupling_parameter": pi_mom, "threshold": MOMENTUM_COUPLING_THRESHOLD}


def _run_particles_once(case, gas_field_npz: Path, wall_stls: list[Path], out_dir: Path, *,
                        progress: bool = True, settings: DemSettings | None = None) -> dict:
    """Run the particle stage of ``case`` through the frozen gas field and write, in
    ``out_dir``: ``collisions.parquet``, ``residence.parquet``, ``dem_meta.json``,
    ``particles/`` (VTK dumps), ``impacts_unrolled.png``, ``impacts_3d.png`` and ``impacts.vtm``
    (:mod:`cfd_dem_cases.impacts_3d`) and the LIGGGHTS deck and log.

    ``wall_stls[k]`` is the wall of layout segment k. Returns the summary (also in
    ``dem_meta.json``). Raises InputError on bad input (including a time step above 20 % of
    the Rayleigh limit) before LIGGGHTS starts, DemRunError if the run fails (the partial log
    is still written with ``complete: false``).
    """
    from predictor.provenance import write_json_atomic

    s = settings or DemSettings.from_case(case)
    src = str(getattr(case, "path", "<case>"))
    s.validate(src)
    out_dir = Path(out_dir)
    cl = case.centreline
    layout = case.layout
    D = float(layout.pipe.diameter_m)
    R = D / 2
    mat = _material_of(case)
    psd = layout.solids.psd
    edges = [float(e) for e in psd.edges_m]
    d_min, d_max = edges[0], edges[-1]
    _check_particle_inputs(src, D, d_max, cl, wall_stls)

    # --- time step (refused before anything runs)
    u_gas = float(case.u_gas_mps)
    E_p, E_w = mat.youngs_modulus_Pa / s.softening, mat.wall.youngs_modulus_Pa / s.softening
    dt, limits, dt_info = case_time_step(case, s)
    gas = load_gas_npz(Path(gas_field_npz))
    rho_g, mu_g = float(gas["rho_kgpm3"]), float(gas["mu_Pas"])
    cell_m, drag_every = _gas_cell_and_drag_interval(gas, s, D, d_min, mat, u_gas, dt)

    # --- files: walls, centreline, gas field, inlet face
    work = out_dir / "liggghts"
    tris, wall_names = _write_walls_and_line(work, out_dir, wall_stls, cl)
    slices, slice_of_cell = coupling_slices(gas, Path(gas_field_npz))
    write_gas_binary(gas, work / "gas.bin", s.pressure_gradient, slice_of_cell)
    v_in = s.feed_velocity_fraction * u_gas
    t0, insert_every = _write_inlet_face(work, src, cl, D, d_max, v_in, dt)

    # --- deck and run
    feed_kgps = s.feed_fraction * float(layout.solids.mass_flow_kgps)
    templates = psd_templates(edges, [float(w) for w in psd.mass_fractions], s.sub_diameters)
    n_steps = int(round(s.duration_s / dt))
    deck_text = _particle_deck(s, mat, tris, wall_names, D=D, d_max=d_max, dt=dt, n_steps=n_steps,
                               templates=templates, feed_kgps=feed_kgps, v_in=v_in * t0, insert_every=insert_every,
                               rho_g=rho_g, mu_g=mu_g, cell_m=cell_m, drag_every=drag_every, slices=slices)
    res = run_deck(deck_text, work, n_procs=s.n_procs, progress=progress, total_steps=n_steps)
    if not s.log_collisions:
        if res["interrupted"] is not None:
            raise res["interrupted"]
        return _unlogged_summary(res, s, out_dir, dt, n_steps, drag_every, feed_kgps)

    # --- logs -> Parquet, slice forces, summary, plots
    numerics = {"feed_kgps": feed_kgps, "feed_velocity_mps": v_in, "insert_every_steps": insert_every,
                "dt_s": dt, "steps": n_steps, "drag_every_steps": drag_every, "softening": s.softening,
                "youngs_modulus_used_Pa": E_p, "wall_youngs_modulus_used_Pa": E_w, "time_step": dt_info}
    status, meta, summary_log, steady = _convert_logs(case, gas_field_npz, work, out_dir, s, res, u_gas, numerics)
    slice_forces = _write_slice_forces(work, out_dir, slices)
    summary = _run_summary(s, res, status, summary_log, steady, slice_forces, numerics, templates,
                           solids_loading_ratio=feed_kgps / (rho_g * u_gas * math.pi * R * R))
    _draw_impact_plots(summary, out_dir, cl, wall_stls, meta["provenance"], gas_field_npz)
    write_json_atomic(out_dir / "dem_meta.json", {"format_version": 1, "summary": summary,
                                                  "provenance": meta["provenance"]})
    if res["interrupted"] is not None:
        raise res["interrupted"]
    if res["returncode"] != 0 or not summary_log["complete"]:
        msg = "; ".join(status.get("messages", [])) or res["error"] or res["stderr"].strip()[-500:]
        raise DemRunError(f"LIGGGHTS particle run failed in {work}: {msg} "
                          f"(partial log written with complete = false)")
    return summary


def _check_particle_inputs(src: str, D: float, d_max: float, cl, wall_stls: list[Path]) -> None:
    """Particles below D/2, one existing wall STL per layout segment (InputError otherwise)."""
    if d_max >= 0.5 * D:
        raise InputError(src, "layout.solids.psd.edges_m", d_max, f"particles must be smaller than D/2 = {D / 2:g} m")
    if len(wall_stls) != len(cl.segments):
        raise InputError(src, "wall_stls", len(wall_stls), f"need one STL per segment ({len(cl.segments)})")
    for p in wall_stls:
        if not Path(p).is_file():
            raise InputError(str(p), "<file>", str(p), "wall STL does not exist (run `cfd-dem mesh` first)")


def _gas_cell_and_drag_interval(gas: dict, s: DemSettings, D: float, d_min: float, mat, u_gas: float,
                                dt: float) -> tuple[float, int]:
    """(typical gas cell size, steps between gas force updates): the cell size is the cube root
    of the median cell volume (D^3/64 per cell if the field has no volumes); the interval is
    ``s.drag_every`` or :func:`drag_update_interval` for the smallest particle at a slip of u_gas."""
    rho_g, mu_g = float(gas["rho_kgpm3"]), float(gas["mu_Pas"])
    vols = np.asarray(gas.get("cell_volumes_m3", np.full(len(gas["cell_centres_m"]), D ** 3 / 64)), float)
    cell_m = float(np.cbrt(np.median(vols)))
    drag_every = s.drag_every or drag_update_interval(d_min, mat.density_kgpm3, rho_g, mu_g, mat.sphericity,
                                                      u_gas, cell_m, u_gas, dt)
    return cell_m, drag_every


def _write_walls_and_line(work: Path, out_dir: Path, wall_stls: list[Path], cl) -> tuple[list[np.ndarray], list[str]]:
    """Fresh ``work`` (with ``raw/``) and ``out_dir/particles``; ASCII copies of the wall STLs,
    the wall and centreline tables of fix attrition/log. Returns (triangles per wall, STL names)."""
    if work.exists():
        shutil.rmtree(work)
    (work / "raw").mkdir(parents=True)
    if (out_dir / "particles").exists():  # no stale dumps of an earlier run or coupling pass
        shutil.rmtree(out_dir / "particles")
    (out_dir / "particles").mkdir(parents=True)
    tris = [read_stl_any(Path(p)) for p in wall_stls]
    wall_names = []
    for k, p in enumerate(wall_stls):
        dst = work / f"wall_{k}.stl"
        _write_ascii_stl(dst, f"wall_{k}", tris[k])  # ASCII copy: LIGGGHTS reads it reliably
        wall_names.append(dst.name)
    write_wall_table(tris, work / "walls.txt")
    write_line_table(cl, work / "line.txt")
    return tris, wall_names


def _write_inlet_face(work: Path, src: str, cl, D: float, d_max: float, v_in: float,
                      dt: float) -> tuple[np.ndarray, int]:
    """Inlet: planar face normal to the first tangent (``work/inlet.stl``); insert/stream generates
    the particles in the face extruded upstream (against the insertion velocity) by v dt
    insert_every: the face sits one extrusion length plus a particle radius downstream of the
    inlet plane. Returns (first tangent, insert_every)."""
    R = D / 2
    g0 = cl.segments[0]
    t0, n1, n2 = (np.asarray(a)[0] for a in cl.frame(np.array([0.0])))
    R_in = R * math.cos(math.pi / 8)  # inscribed radius of an octagon: conservative for any facetting
    r_face = R_in - 0.5 * d_max - 0.002 * D
    if r_face <= 0.5 * d_max:
        raise InputError(src, "layout.solids.psd.edges_m", d_max, "particles too large for the inlet face")
    extrude = 2.5 * d_max
    insert_every = max(1, int(math.ceil(extrude / (v_in * dt))))
    s_face = insert_every * v_in * dt + 0.5 * d_max + 0.001
    if g0.kind != "straight" or g0.length_m < s_face + d_max:
        raise InputError(src, "layout.segments[0]", g0.kind,
                         f"the DEM feed needs a first straight of at least {s_face + d_max:.3g} m")
    face = _disc(cl.point(np.array([s_face]))[0], t0, n1, n2, r_face)
    _write_ascii_stl(work / "inlet.stl", "inlet", face)
    return t0, insert_every


def _particle_deck(s: DemSettings, mat, tris: list[np.ndarray], wall_names: list[str], *, D: float, d_max: float,
                   dt: float, n_steps: int, templates: list[tuple[float, float]], feed_kgps: float,
                   v_in: np.ndarray, insert_every: int, rho_g: float, mu_g: float, cell_m: float,
                   drag_every: int, slices: list | None) -> str:
    """The LIGGGHTS deck of a particle run: box, contact law, wall meshes, feed (``v_in``: the
    insertion velocity vector), gravity, gas drag, integration, collision log, output."""
    # --- box: walls plus a margin (a mesh exactly on the box boundary is rejected)
    allv = np.concatenate([t.reshape(-1, 3) for t in tris])
    margin = d_max + 0.004
    box_lo, box_hi = allv.min(0) - margin, allv.max(0) + margin
    sd = seeds(s.seed, len(templates) + 3)
    dump_every = max(1, int(round(s.dump_interval_s / dt)))
    skin = s.skin_fraction * d_max
    # neighbour bins: LIGGGHTS' default (half the cutoff) gives millions of empty bins in a
    # long line and the mesh neighbour lists scan them all; D/5 is 17-20x faster (measured)
    binsize = max(d_max + skin, D / 5)

    deck = [deck_header(box_lo, box_hi, skin, dt, binsize_m=binsize), material_block_from(mat, s.softening)]
    for k, name in enumerate(wall_names):
        # long straight segments have slender facets: accept small element angles
        deck.append(f"fix w{k} all mesh/surface file {name} type {WALL_TYPE} curvature 1e-4")
    deck.append("fix walls all wall/gran model hertz tangential history rolling_friction cdt mesh "
                f"n_meshes {len(wall_names)} meshes " + " ".join(f"w{k}" for k in range(len(wall_names))))
    deck += _feed_lines(s, mat, templates, sd, feed_kgps, v_in, insert_every)
    deck.append(f"fix grav all gravity {G_MPS2} vector 0 0 -1")
    if s.gas_drag:
        deck.append(f"fix drag all gas/drag field gas.bin rho {rho_g:.9g} mu {mu_g:.9g} sphericity "
                    f"{mat.sphericity:.9g} every {drag_every} dispersion {'yes' if s.dispersion else 'no'} "
                    f"pressure_gradient {'yes' if s.pressure_gradient else 'no'} seed {sd[-1]} "
                    f"binsize {cell_m:.9g}"
                    + (f" slices {len(slices)} start {s.log_start_s:.9g} out slice_impulse.txt" if slices else ""))
    deck.append("fix integr all nve/sphere")
    if s.log_collisions:
        deck.append(f"fix log all attrition/log prefix raw/attr walls walls.txt line line.txt pipe_radius {D / 2:.9g} "
                    f"rmax {d_max / 2:.9g} start {s.log_start_s:.9g} residence_every {s.residence_every} "
                    f"gravity 0 0 {-G_MPS2}"
                    + _roughness_keywords(s.wall_roughness_deg, s.wall_roughness_relative, sd[-1] + 7))
    deck.append("thermo_style custom step time atoms ke cpu\nthermo_modify lost ignore norm no")
    # without fix attrition/log the particle-steps come from the thermo atom counts: sample finer
    deck.append(f"thermo {max(1, n_steps // (50 if s.log_collisions else 1000))}")
    deck.append(f"dump dmp all custom/vtk {dump_every} ../particles/particles_*.vtk id type x y z vx vy vz radius")
    deck.append(f"run {n_steps}")
    return "\n".join(deck) + "\n"


def _feed_lines(s: DemSettings, mat, templates: list[tuple[float, float]], sd: list[int], feed_kgps: float,
                v_in: np.ndarray, insert_every: int) -> list[str]:
    """Deck lines of the continuous feed: inlet face mesh, one sphere template per (diameter,
    mass fraction), their mass-based distribution and fix insert/stream through the face."""
    lines = [f"fix inface all mesh/surface/planar file inlet.stl type {WALL_TYPE}"]
    tpl = []
    for j, (d, w) in enumerate(templates):
        lines.append(f"fix pt{j} all particletemplate/sphere {sd[j]} atom_type 1 density constant "
                     f"{mat.density_kgpm3:.9g} radius constant {d / 2:.9g}")
        tpl.append(f"pt{j} {w:.12g}")
    lines.append(f"fix pdd all particledistribution/discrete/massbased {sd[-3]} {len(templates)} " + " ".join(tpl))
    nins = "INF" if s.max_particles is None else str(int(s.max_particles))
    lines.append(f"fix ins all insert/stream seed {sd[-2]} distributiontemplate pdd nparticles {nins} "
                 f"massrate {feed_kgps:.9g} insert_every {insert_every} overlapcheck yes all_in yes "
                 f"vel constant {v_in[0]:.9g} {v_in[1]:.9g} {v_in[2]:.9g} insertion_face inface")
    return lines


def _convert_logs(case, gas_field_npz: Path, work: Path, out_dir: Path, s: DemSettings, res: dict,
                  u_gas: float, numerics: dict) -> tuple[dict, dict, dict, dict]:
    """Raw logs of fix attrition/log -> ``collisions.parquet`` and ``residence.parquet``
    (:func:`cfd_dem_cases.collision_log.convert`), a stopped run's log marked incomplete.
    Returns (status, meta, conversion summary, steady-state numbers)."""
    from predictor.provenance import provenance

    cl = case.centreline
    R = float(case.layout.pipe.diameter_m) / 2
    dt = numerics["dt_s"]
    status = collision_log.read_status(work / "raw" / "attr")
    stopped = None
    if res["interrupted"] is not None:        # a signal: the partial log is kept, marked incomplete
        t_reached = _time_reached(work / "screen.txt", dt)
        stopped = (f"{res['interrupted']} at t = {t_reached:g} s simulated: the log is partial", t_reached)
        status = collision_log.mark_interrupted(status, *stopped)
    meta = {"case": case.to_dict() if hasattr(case, "to_dict") else {"name": getattr(case, "name", "")},
            "layout": _layout_dict(case.layout), "u_gas_mps": u_gas,
            "provenance": provenance("cfd-dem", _input_files(case, gas_field_npz), seed=s.seed)}
    steady = _steady_state(work, cl, R, s.log_start_s, float(status.get("t_s", 0.0)))
    meta.update({"solids_fraction_mean": steady["phi_mean"], "t_first_exit_s": steady["t_first_exit"],
                 "steady_state_note": steady["steady_note"],
                 "dem": {"dt_s": dt, "drag_every_steps": numerics["drag_every_steps"], "softening": s.softening,
                         "youngs_modulus_used_Pa": numerics["youngs_modulus_used_Pa"],
                         "wall_youngs_modulus_used_Pa": numerics["wall_youngs_modulus_used_Pa"],
                         "coupling": "one-way, frozen gas field", "drag": "Haider-Levenspiel",
                         "turbulent_dispersion": s.dispersion, "pressure_gradient_force": s.pressure_gradient,
                         "feed_kgps": numerics["feed_kgps"], "feed_fraction": s.feed_fraction,
                         "onset_velocity_error_bound": "|a_drag| dt / 2 (gravity corrected to the touching instant)"}})
    summary_log = collision_log.convert(work / "raw" / "attr", cl, out_dir, meta, s.log_start_s, stopped)
    return status, meta, summary_log, steady


def _steady_state(work: Path, cl, R: float, log_start_s: float, t_end: float) -> dict:
    """Mean solids fraction over the log window and whether logging started in a steady state:
    after the first particles had passed the outlet (``t_end``: the time the log reached)."""
    pipe_vol = math.pi * R * R * cl.length_m
    _, res_rows, _ = collision_log.read_raw(work / "raw" / "attr")
    phi_mean = _mean_solids_fraction(res_rows, log_start_s, t_end, pipe_vol)
    # steady state: logging should start after the first particles have passed the outlet
    last = len(cl.segments) - 1
    exits = res_rows[(res_rows[:, 2] == last) & np.isfinite(res_rows[:, 4]), 4] if len(res_rows) else np.zeros(0)
    t_first_exit = float(exits.min()) if len(exits) else None
    steady_note = ("" if t_first_exit is not None and t_first_exit <= log_start_s else
                   "logging started before the first particle left the line: the log is not from a "
                   "steady state (increase log_start_s / duration_s)")
    return {"t_end": t_end, "phi_mean": phi_mean, "t_first_exit": t_first_exit, "steady_note": steady_note}


def _write_slice_forces(work: Path, out_dir: Path, slices: list | None) -> list | None:
    """Two-way coupling input for the gas stage: mean force of the particles on the gas per
    slice over the log window (minus the drag impulse on the particles / duration), also
    written to ``slice_forces.json``; None without slices or an impulse record."""
    from predictor.provenance import write_json_atomic

    slice_forces = None
    imp_file = work / "slice_impulse.txt"
    if slices and imp_file.is_file():
        lines = imp_file.read_text().split("\n")
        imp = np.array([[float(v) for v in line.split()] for line in lines[:len(slices)]])
        t0, t1 = (float(v) for v in lines[len(slices)].split())
        if t1 > t0:
            slice_forces = (-imp / (t1 - t0)).tolist()
            write_json_atomic(out_dir / "slice_forces.json", {
                "format_version": 1, "slice_s_m": slices, "slice_forces_on_gas_N": slice_forces,
                "t_start_s": float(t0), "t_end_s": float(t1),
                "note": "mean drag force of the particles on the gas per coupling slice; "
                        "input of cfd_dem_cases.gas.resolve_with_sources"})
    return slice_forces


def _run_summary(s: DemSettings, res: dict, status: dict, summary_log: dict, steady: dict, slice_forces,
                 numerics: dict, templates: list[tuple[float, float]], *, solids_loading_ratio: float) -> dict:
    """Summary of a logged run (``dem_meta.json``): particle and mass counts, events, speed,
    models, numerics, time step check and the LIGGGHTS messages."""
    ps = float(status.get("particle_steps", 0.0))
    t_end, feed_kgps = steady["t_end"], numerics["feed_kgps"]
    return {
        "complete": summary_log["complete"],
        "particles_inserted": int(status.get("inserted", 0)),
        "particles_left": int(status.get("left", 0)),
        "particles_blown_back": int(status.get("back", 0)),
        "particles_in_domain": int(status.get("in_domain", 0)),
        "mass_inserted_kg": status.get("inserted_mass_kg", 0.0),
        "mass_left_kg": status.get("left_mass_kg", 0.0),
        "mass_in_domain_kg": status.get("in_domain_mass_kg", 0.0),
        "events_wall": summary_log["events_wall"], "events_particle": summary_log["events_particle"],
        "events_junction": int(status.get("events_junction", 0)),
        "particle_steps": ps, "wall_time_s": res["wall_time_s"],
        "particle_steps_per_s": ps / res["wall_time_s"] if res["wall_time_s"] > 0 else None,
        "coupling": "one-way (frozen gas field, fix gas/drag)",
        "slice_forces_on_gas_N": slice_forces,
        "drag": "Haider-Levenspiel", "turbulent_dispersion": s.dispersion,
        "pressure_gradient_force": s.pressure_gradient,
        "solids_loading_ratio": solids_loading_ratio,
        "solids_fraction_mean": steady["phi_mean"],
        "t_first_exit_s": steady["t_first_exit"], "steady_state_note": steady["steady_note"],
        # insert/stream may fail to place a batch in a crowded inlet volume (overlap check)
        "feed_achieved_fraction": (status.get("inserted_mass_kg", 0.0) / (feed_kgps * t_end)
                                   if t_end > 0 and s.max_particles is None else None),
        **numerics, "t_end_s": t_end, "t_log_start_s": s.log_start_s,
        "templates": [{"d_m": d, "mass_fraction": w} for d, w in templates],
        "settings": asdict(s), "messages": status.get("messages", []),
        "liggghts_returncode": res["returncode"],
    }


def _draw_impact_plots(summary: dict, out_dir: Path, cl, wall_stls: list[Path], prov: dict,
                       gas_field_npz: Path) -> None:
    """``impacts_unrolled.png``, ``impacts_3d.png`` and ``impacts.vtm``; a failed plot is noted in
    ``summary`` and never loses a run."""
    png = out_dir / "impacts_unrolled.png"
    try:
        plot_unrolled_impacts(out_dir / "collisions.parquet", cl, png)
        summary["impact_plot"] = png.name
    except Exception as exc:  # a plot must never lose a run
        summary["impact_plot_error"] = str(exc)
    try:   # the same impacts on the STL walls in 3D, and as a ParaView file
        from .impacts_3d import draw_impacts_3d

        draw_impacts_3d(out_dir / "collisions.parquet", [Path(p) for p in wall_stls], out_dir / "impacts_3d.png",
                        out_dir / "impacts.vtm", prov, gas_npz=Path(gas_field_npz))
        summary["impact_plot_3d"] = ["impacts_3d.png", "impacts.vtm"]
    except Exception as exc:  # a plot must never lose a run
        summary["impact_plot_3d_error"] = f"{type(exc).__name__}: {exc}"


def thermo_atom_counts(log: Path) -> np.ndarray:
    """(step, atoms) rows of the thermo output of a LIGGGHTS log (``thermo_style custom step
    time atoms ...``); empty (0, 2) if none."""
    rows, inside = [], False
    try:
        text = Path(log).read_text(errors="replace")
    except OSError:
        return np.zeros((0, 2))
    for line in text.splitlines():
        parts = line.split()
        if parts[:1] == ["Step"]:       # thermo header of a run
            inside = True
        elif line.startswith("Loop time of"):
            inside = False
        elif inside and len(parts) >= 3 and parts[0].isdigit():
            try:
                rows.append((int(parts[0]), float(parts[2])))
            except ValueError:
                continue
    return np.asarray(rows, float).reshape(-1, 2)


def loop_time_s(log: Path) -> float | None:
    """LIGGGHTS' own time of the last ``run`` loop ("Loop time of T on ..."), None if absent."""
    loop = None
    try:
        for line in Path(log).read_text(errors="replace").splitlines():
            if line.startswith("Loop time of"):
                loop = float(line.split()[3])
    except (OSError, ValueError, IndexError):
        pass
    return loop


def _unlogged_summary(res: dict, s: DemSettings, out_dir: Path, dt: float, n_steps: int, drag_every: int,
                      feed_kgps: float) -> dict:
    """Summary of a run without ``fix attrition/log`` (``log_collisions = False``, benchmarks):
    no collision or residence log is written; particle-steps are the trapezoidal sum of the
    thermo atom counts (sampled every n_steps / 1000 steps), the loop time is LIGGGHTS' own."""
    from predictor.provenance import provenance, write_json_atomic

    rows = thermo_atom_counts(res["log"])
    ps = float(np.sum(0.5 * (rows[1:, 1] + rows[:-1, 1]) * np.diff(rows[:, 0]))) if len(rows) > 1 else 0.0
    loop = loop_time_s(res["log"])
    summary = {
        "complete": res["returncode"] == 0, "collision_logging": False, "gas_drag": s.gas_drag,
        "particles_in_domain": int(rows[-1, 1]) if len(rows) else 0,
        "particle_steps": ps, "particle_steps_source": "thermo atom counts (trapezoidal)",
        "wall_time_s": res["wall_time_s"], "loop_time_s": loop,
        "particle_steps_per_s": ps / res["wall_time_s"] if res["wall_time_s"] > 0 else None,
        "dt_s": dt, "steps": n_steps, "drag_every_steps": drag_every if s.gas_drag else None,
        "feed_kgps": feed_kgps, "settings": asdict(s), "liggghts_returncode": res["returncode"],
    }
    write_json_atomic(Path(out_dir) / "dem_meta.json", {"format_version": 1, "summary": summary,
                                                        "provenance": provenance("cfd-dem", seed=s.seed)})
    if res["returncode"] != 0:
        raise DemRunError(f"LIGGGHTS particle run failed in {Path(out_dir) / 'liggghts'}: "
                          f"{res['error'] or res['stderr'].strip()[-500:]}")
    return summary


def _layout_dict(layout) -> dict:
    try:
        from predictor.layout import layout_to_dict

        return layout_to_dict(layout)
    except Exception:
        return {"name": getattr(layout, "name", "")}


def _mean_solids_fraction(res: np.ndarray, t0: float, t1: float, pipe_volume_m3: float) -> float:
    """Time-averaged solids volume fraction in [t0, t1] from the residence passages."""
    if len(res) == 0 or t1 <= t0:
        return 0.0
    enter = np.maximum(res[:, 3], t0)
    exit_ = np.minimum(np.where(np.isnan(res[:, 4]), t1, res[:, 4]), t1)
    dur = np.clip(exit_ - enter, 0.0, None)
    vol = math.pi / 6 * res[:, 1] ** 3
    return float(np.sum(vol * dur) / (pipe_volume_m3 * (t1 - t0)))


def unrolled_coordinates(centreline, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, circumferential angle in deg) of points on the pipe wall; angle 0 along the first
    frame normal (parallel transported), increasing about the tangent."""
    s, _, _ = centreline.project(xyz)
    t, n1, n2 = centreline.frame(s)
    rel = xyz - centreline.point(s)
    return s, np.degrees(np.arctan2(np.sum(rel * n2, -1), np.sum(rel * n1, -1)))


def plot_unrolled_impacts(collisions: Path, centreline, png: Path) -> None:
    """Wall impact positions on the unrolled pipe wall, coloured by normal impact velocity."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df, _ = collision_log.read_collision_log(collisions)
    w = df[df["kind"] == "wall"]
    fig, ax = plt.subplots(figsize=(10, 4))
    if len(w):
        s, ang = unrolled_coordinates(centreline, w[["x_m", "y_m", "z_m"]].to_numpy())
        sc = ax.scatter(s, ang, c=w["vn_mps"], s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="normal impact velocity (m/s)")
    for e in centreline.s_edges_m:
        ax.axvline(e, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("arc length s (m)")
    ax.set_ylabel("circumferential angle (deg)")
    ax.set_ylim(-180, 180)
    ax.set_title(f"wall impacts ({len(w)}); dashed: segment junctions")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------- validation runs
@dataclass
class FreeParticle:
    """A particle created at a position with a velocity (validation decks)."""

    x_m: tuple[float, float, float]
    v_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    d_m: float = 0.01
    rho_kgpm3: float = 2300.0


# the contact law of the validation decks: gangue on steel (data/materials/gangue.toml)
VALIDATION_CONTACT = {"E_p": 2.5e10, "nu_p": 0.25, "E_w": 1.82e11, "nu_w": 0.3, "e_pp": 0.55, "e_pw": 0.5,
                      "mu_pp": 0.68, "mu_pw": 0.5, "mur_pp": 0.15, "mur_pw": 0.05}


def run_validation_deck(work_dir: Path, particles: list[FreeParticle], *, dt_s: float, steps: int,
                        box_lo=(-0.1, -0.1, -0.05), box_hi=(0.1, 0.1, 0.5), plate_z_m: float | None = 0.0,
                        plate_half_m: float = 0.05, gravity: bool = True, gas_npz: Path | None = None,
                        drag_every: int = 1, sphericity: float = 1.0, dispersion: bool = False,
                        contact: dict | None = None, log_start_s: float = 0.0,
                        plate_split_x_m: float | None = None, pressure_gradient: bool = False,
                        n_procs: int = 1, roughness_deg: float = 0.0, roughness_seed: int = 1,
                        roughness_relative: float = 0.0) -> dict:
    """Small LIGGGHTS run with the production contact model and fixes, for validation tests:
    a few particles, an optional horizontal plate (wall mesh, segment 0) at ``plate_z_m``,
    gravity and an optional gas field. With ``plate_split_x_m`` the plate is two meshes
    (segments 0 and 1) meeting at that x (a segment junction). Returns the raw events
    (n, 16), the status and the final particle states (id, x, v) from a dump of the last step."""
    work_dir = Path(work_dir)
    if work_dir.exists():
        shutil.rmtree(work_dir)
    (work_dir / "raw").mkdir(parents=True)
    # n_procs > 1: MPI ranks side by side along x (the sub-domain boundary lies at the box centre)
    c = {**VALIDATION_CONTACT, **(contact or {})}
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    h = plate_half_m
    z = plate_z_m if plate_z_m is not None else lo[2] + 0.5 * (hi[2] - lo[2])
    plate = np.array([[[-h, -h, z], [h, -h, z], [h, h, z]], [[-h, -h, z], [h, h, z], [-h, h, z]]])
    if plate_z_m is None:  # far outside the particles' reach: only to satisfy the fix
        plate = plate * 0.01 + np.array([lo[0] + 0.01 * (hi[0] - lo[0]), lo[1] + 0.01 * (hi[1] - lo[1]), 0]) \
            + np.array([0, 0, lo[2] + 0.01 * (hi[2] - lo[2]) - plate[0, 0, 2] * 0.01])
    if plate_z_m is not None and plate_split_x_m is not None:
        xs = plate_split_x_m
        plates = [np.array([[[-h, -h, z], [xs, -h, z], [xs, h, z]], [[-h, -h, z], [xs, h, z], [-h, h, z]]]),
                  np.array([[[xs, -h, z], [h, -h, z], [h, h, z]], [[xs, -h, z], [h, h, z], [xs, h, z]]])]
    else:
        plates = [plate]
    for k, pl in enumerate(plates):
        _write_ascii_stl(work_dir / f"plate{k}.stl", f"plate{k}", pl)
    write_wall_table(plates, work_dir / "walls.txt")
    L = float(np.max(hi - lo)) * 10
    (work_dir / "line.txt").write_text(f"1 {2 * L:.9g}\n0 0 {2 * L:.9g} {-L:.9g} 0 0 1 0 0\n")
    rmax = max(p.d_m for p in particles) / 2
    deck = [deck_header(lo, hi, 0.5 * rmax, dt_s, binsize_m=max(3 * rmax, float(np.max(hi - lo)) / 100)),
            material_block(c["E_p"], c["nu_p"], c["E_w"], c["nu_w"], c["e_pp"], c["e_pw"], c["mu_pp"],
                           c["mu_pw"], c["mur_pp"], c["mur_pw"])]
    if plate_z_m is not None:
        for k in range(len(plates)):
            deck.append(f"fix plate{k} all mesh/surface file plate{k}.stl type {WALL_TYPE}")
        deck.append("fix wall all wall/gran model hertz tangential history rolling_friction cdt mesh "
                    f"n_meshes {len(plates)} meshes " + " ".join(f"plate{k}" for k in range(len(plates))))
    for k, p in enumerate(particles, start=1):
        deck.append(f"create_atoms 1 single {p.x_m[0]:.12g} {p.x_m[1]:.12g} {p.x_m[2]:.12g} units box")
        deck.append(f"set atom {k} diameter {p.d_m:.12g} density {p.rho_kgpm3:.12g} "
                    f"vx {p.v_mps[0]:.12g} vy {p.v_mps[1]:.12g} vz {p.v_mps[2]:.12g}")
    if gravity:
        deck.append(f"fix grav all gravity {G_MPS2} vector 0 0 -1")
    if gas_npz is not None:
        gas = load_gas_npz(Path(gas_npz))
        write_gas_binary(gas, work_dir / "gas.bin", pressure_gradient)
        deck.append(f"fix drag all gas/drag field gas.bin rho {float(gas['rho_kgpm3']):.9g} mu "
                    f"{float(gas['mu_Pas']):.9g} sphericity {sphericity:.9g} every {drag_every} "
                    f"dispersion {'yes' if dispersion else 'no'} "
                    f"pressure_gradient {'yes' if pressure_gradient else 'no'}")
    deck.append("fix integr all nve/sphere")
    deck.append(f"fix log all attrition/log prefix raw/attr walls walls.txt line line.txt pipe_radius {L:.9g} "
                f"rmax {rmax:.9g} start {log_start_s:.9g} residence_every 10"
                + (f" gravity 0 0 {-G_MPS2}" if gravity else "")
                + _roughness_keywords(roughness_deg, roughness_relative, roughness_seed))
    deck.append("thermo_style custom step time atoms ke\nthermo_modify lost ignore norm no")
    deck.append(f"thermo {max(1, steps // 10)}")
    deck.append(f"dump fin all custom {steps} final.*.txt id x y z vx vy vz")
    deck.append(f"run {steps}")
    if n_procs > 1:
        deck.insert(0, f"processors {int(n_procs)} 1 1")
    res = run_deck("\n".join(deck) + "\n", work_dir, n_procs=n_procs)
    if res["interrupted"] is not None:
        raise res["interrupted"]
    ev, rows, status = collision_log.read_raw(work_dir / "raw" / "attr")
    final = None
    f = work_dir / f"final.{steps}.txt"
    if f.is_file():
        lines = f.read_text().splitlines()
        i = lines.index(next(line for line in lines if line.startswith("ITEM: ATOMS")))
        final = np.loadtxt(lines[i + 1:], ndmin=2)
        final = final[np.argsort(final[:, 0])]
    return {"events": ev, "residence": rows, "status": status, "final": final,
            "returncode": res["returncode"], "wall_time_s": res["wall_time_s"], "log": res["log"]}
