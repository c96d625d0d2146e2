/* fix gas/drag -- gas forces on the particles from a frozen (exported) CFD gas field.

Syntax:
  fix ID group gas/drag field FILE rho RHO mu MU sphericity PHI every N
      [dispersion yes|no] [pressure_gradient yes|no] [seed S] [eddy_factor C] [binsize H]
      [slices NS start T0 out FILE2]

  FILE  binary gas field written by cfd_dem_cases/dem.py from gas_field.npz: int64 ncell,
        then float64 blocks cell centres (ncell x 3), U (ncell x 3), k (ncell), epsilon
        (ncell), grad p (ncell x 3), coupling slice index (ncell, -1: none)
  N     the force is evaluated every N steps and held constant in between (N dt must be
        small against the particle relaxation time; dem.py chooses and records it)

Each particle takes the gas state of the nearest cell centre (uniform bins of the centres,
bin size H, default: about two centres per bin of the bounding box).
Drag: F = 1/2 rho C_D (pi d^2 / 4) |u - v| (u - v), u = U + u', with the Haider and
Levenspiel (1989) correlation for sphericity phi:
  C_D = 24/Re (1 + A Re^B) + C / (1 + D/Re), Re = rho |u - v| d / mu,
  A = exp(2.3288 - 6.4581 phi + 2.4486 phi^2), B = 0.0964 + 0.5565 phi,
  C = exp(4.905 - 13.8944 phi + 18.4222 phi^2 - 10.2599 phi^3),
  D = exp(1.4681 + 12.2584 phi - 20.7322 phi^2 + 15.8855 phi^3).
Turbulent dispersion (discrete random walk): u' is Gaussian with standard deviation
sqrt(2k/3) per component, held for an eddy lifetime C k / epsilon (C = eddy_factor, 0.3).
Pressure gradient force (optional): F = -V_p grad p.
Global vector: 1 = force updates, 2 = lookups outside the binned field.
Two-way coupling output (slices NS): from time T0 on, the drag impulse on the particles is
summed per coupling slice of the particle's cell (all ranks) and written at the end of the
run to FILE2 (NS lines "fx fy fz" in N s, and a last line "T0 t_end").
*/
#include "fix_gas_drag.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <stdint.h>
#include <algorithm>
#include <mpi.h>

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "memory.h"
#include "update.h"

using namespace LAMMPS_NS;
using namespace FixConst;

FixGasDrag::FixGasDrag(LAMMPS *lmp, int narg, char **arg)
  : Fix(lmp, narg, arg), state(0), gauss(0.0, 1.0)
{
  const char *file = 0;
  rho_g = mu_g = phi = -1.0;
  every = 1;
  dispersion = true;
  pgrad = false;
  eddy_factor = 0.3;
  long seed = 12345;
  bh_request = 0.0;
  nslice = 0;
  slice_start = 0.0;
  for (int iarg = 3; iarg < narg; iarg += 2) {
    if (iarg + 1 >= narg) error->all(FLERR, "fix gas/drag: keyword without value");
    const char *kw = arg[iarg], *v = arg[iarg+1];
    if (strcmp(kw, "field") == 0) file = v;
    else if (strcmp(kw, "rho") == 0) rho_g = atof(v);
    else if (strcmp(kw, "mu") == 0) mu_g = atof(v);
    else if (strcmp(kw, "sphericity") == 0) phi = atof(v);
    else if (strcmp(kw, "every") == 0) every = atoi(v);
    else if (strcmp(kw, "dispersion") == 0) dispersion = strcmp(v, "yes") == 0;
    else if (strcmp(kw, "pressure_gradient") == 0) pgrad = strcmp(v, "yes") == 0;
    else if (strcmp(kw, "seed") == 0) seed = atol(v);
    else if (strcmp(kw, "eddy_factor") == 0) eddy_factor = atof(v);
    else if (strcmp(kw, "binsize") == 0) bh_request = atof(v);
    else if (strcmp(kw, "slices") == 0) nslice = atoi(v);
    else if (strcmp(kw, "start") == 0) slice_start = atof(v);
    else if (strcmp(kw, "out") == 0) slice_file = v;
    else error->all(FLERR, "fix gas/drag: unknown keyword");
  }
  if (!file || rho_g <= 0.0 || mu_g <= 0.0 || phi <= 0.0 || phi > 1.0 || every < 1)
    error->all(FLERR, "fix gas/drag: needs field, rho > 0, mu > 0, 0 < sphericity <= 1, every >= 1");
  if (!atom->radius_flag || !atom->rmass_flag) error->all(FLERR, "fix gas/drag needs atom_style sphere/granular");
  if (nslice < 0 || (nslice > 0 && slice_file.empty())) error->all(FLERR, "fix gas/drag: slices needs out FILE");
  impulse.assign(3*(size_t)std::max(nslice, 0), 0.0);
  hl_A = std::exp(2.3288 - 6.4581*phi + 2.4486*phi*phi);
  hl_B = 0.0964 + 0.5565*phi;
  hl_C = std::exp(4.905 - 13.8944*phi + 18.4222*phi*phi - 10.2599*phi*phi*phi);
  hl_D = std::exp(1.4681 + 12.2584*phi - 20.7322*phi*phi + 15.8855*phi*phi*phi);
  rng.seed((unsigned long long) seed*1000003ULL + comm->me);
  load_field(file);
  n_updates = n_far = 0.0;
  vector_flag = 1;
  size_vector = 2;
  global_freq = 1;
  extvector = 0;

  grow_arrays(atom->nmax);
  atom->add_callback(0);
  for (int i = 0; i < atom->nmax; i++) state[i][C_TAG] = -1.0;
}

FixGasDrag::~FixGasDrag()
{
  atom->delete_callback(id, 0);
  memory->destroy(state);
}

int FixGasDrag::setmask() { return POST_FORCE | POST_RUN; }

void FixGasDrag::load_field(const char *file)
{
  FILE *f = fopen(file, "rb");
  if (!f) error->one(FLERR, "fix gas/drag: cannot open gas field file");
  int64_t n = 0;
  if (fread(&n, sizeof(n), 1, f) != 1 || n <= 0) error->one(FLERR, "fix gas/drag: bad gas field header");
  ncell = (int) n;
  xc.resize(3*n); U.resize(3*n); k.resize(n); eps.resize(n); gradp.resize(3*n); slice.resize(n);
  bool ok = fread(&xc[0], sizeof(double), 3*n, f) == (size_t) 3*n
         && fread(&U[0], sizeof(double), 3*n, f) == (size_t) 3*n
         && fread(&k[0], sizeof(double), n, f) == (size_t) n
         && fread(&eps[0], sizeof(double), n, f) == (size_t) n
         && fread(&gradp[0], sizeof(double), 3*n, f) == (size_t) 3*n
         && fread(&slice[0], sizeof(double), n, f) == (size_t) n;
  fclose(f);
  if (!ok) error->one(FLERR, "fix gas/drag: truncated gas field file");

  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (int c = 0; c < ncell; c++)
    for (int d = 0; d < 3; d++) { lo[d] = std::min(lo[d], xc[3*c+d]); hi[d] = std::max(hi[d], xc[3*c+d]); }
  // bin size: requested (typical cell size, from dem.py) or about 2 centres per bin of the
  // bounding box
  double vol = 1.0;
  for (int d = 0; d < 3; d++) vol *= std::max(hi[d] - lo[d], 1e-6);
  bh = bh_request > 0.0 ? bh_request : std::cbrt(2.0*vol/ncell);
  for (;;) {
    double nbt = 1.0;
    for (int d = 0; d < 3; d++) { blo[d] = lo[d] - 0.5*bh; nb[d] = (int) std::ceil((hi[d] - blo[d])/bh) + 1; nbt *= nb[d]; }
    if (nbt < 8e6) break;
    bh *= 1.25;
  }
  const size_t nbt = (size_t) nb[0]*nb[1]*nb[2];
  std::vector<int> cnt(nbt, 0), bin(ncell);
  for (int c = 0; c < ncell; c++) {
    int i = (int) ((xc[3*c]-blo[0])/bh), j = (int) ((xc[3*c+1]-blo[1])/bh), l = (int) ((xc[3*c+2]-blo[2])/bh);
    bin[c] = (int) (((size_t) i*nb[1] + j)*nb[2] + l);
    cnt[bin[c]]++;
  }
  bstart.assign(nbt + 1, 0);
  for (size_t b = 0; b < nbt; b++) bstart[b+1] = bstart[b] + cnt[b];
  bitems.resize(ncell);
  std::fill(cnt.begin(), cnt.end(), 0);
  for (int c = 0; c < ncell; c++) bitems[bstart[bin[c]] + cnt[bin[c]]++] = c;
}

int FixGasDrag::nearest_cell(const double *x)
{
  int idx[3];
  bool outside = false;
  for (int d = 0; d < 3; d++) {
    int v = (int) std::floor((x[d]-blo[d])/bh);
    if (v < 0) { v = 0; outside = true; }
    if (v >= nb[d]) { v = nb[d]-1; outside = true; }
    idx[d] = v;
  }
  if (outside) n_far += 1.0;
  int best = -1;
  double bestd2 = 1e300;
  // search growing shells of bins until the nearest centre found cannot be beaten
  for (int ring = 0; ring < 64; ring++) {
    for (int i = idx[0]-ring; i <= idx[0]+ring; i++) {
      if (i < 0 || i >= nb[0]) continue;
      for (int j = idx[1]-ring; j <= idx[1]+ring; j++) {
        if (j < 0 || j >= nb[1]) continue;
        for (int l = idx[2]-ring; l <= idx[2]+ring; l++) {
          if (l < 0 || l >= nb[2]) continue;
          if (std::max(std::max(std::abs(i-idx[0]), std::abs(j-idx[1])), std::abs(l-idx[2])) != ring) continue;
          size_t b = ((size_t) i*nb[1] + j)*nb[2] + l;
          for (int q = bstart[b]; q < bstart[b+1]; q++) {
            int c = bitems[q];
            double dx = x[0]-xc[3*c], dy = x[1]-xc[3*c+1], dz = x[2]-xc[3*c+2];
            double d2 = dx*dx + dy*dy + dz*dz;
            if (d2 < bestd2) { bestd2 = d2; best = c; }
          }
        }
      }
    }
    // any centre outside the searched block is at least ring*bh away
    if (best >= 0 && std::sqrt(bestd2) <= ring*bh) break;
    if (best >= 0 && ring >= 2) break;
  }
  return best;
}

void FixGasDrag::update_forces(bool all)
{
  double **x = atom->x, **v = atom->v, *radius = atom->radius;
  const int nlocal = atom->nlocal;
  const double dt_hold = every*update->dt;
  for (int i = 0; i < nlocal; i++) {
    double *s = state[i];
    const bool fresh = s[C_TAG] != (double) atom->tag[i];
    if (!all && !fresh) continue;
    if (fresh) {
      s[C_TAG] = atom->tag[i];
      s[C_UP] = s[C_UP+1] = s[C_UP+2] = 0.0;
      s[C_TEDDY] = 0.0;
    }
    const int c = nearest_cell(x[i]);
    if (c < 0) {
      for (int d = 0; d < 3; d++) s[C_F+d] = s[C_FP+d] = 0.0;
      s[C_SLICE] = -1.0;
      continue;
    }
    s[C_SLICE] = slice[c];
    if (dispersion) {
      s[C_TEDDY] -= dt_hold;
      if (s[C_TEDDY] <= 0.0) {
        const double kk = std::max(k[c], 0.0), ee = std::max(eps[c], 1e-30);
        const double sig = std::sqrt(2.0*kk/3.0);
        for (int d = 0; d < 3; d++) s[C_UP+d] = sig*gauss(rng);
        s[C_TEDDY] = eddy_factor*kk/ee;
      }
    }
    const double dp = 2.0*radius[i];
    double ur[3], urm = 0.0;
    for (int d = 0; d < 3; d++) { ur[d] = U[3*c+d] + s[C_UP+d] - v[i][d]; urm += ur[d]*ur[d]; }
    urm = std::sqrt(urm);
    double fac = 0.0;
    if (urm > 0.0) {
      const double Re = rho_g*urm*dp/mu_g;
      const double cd = 24.0/Re*(1.0 + hl_A*std::pow(Re, hl_B)) + hl_C/(1.0 + hl_D/Re);
      fac = 0.5*rho_g*cd*(M_PI*0.25*dp*dp)*urm;
    }
    for (int d = 0; d < 3; d++) s[C_F+d] = fac*ur[d];
    const double vp = M_PI*dp*dp*dp/6.0;
    for (int d = 0; d < 3; d++) s[C_FP+d] = pgrad ? -vp*gradp[3*c+d] : 0.0;
  }
  if (all) n_updates += 1.0;
}

void FixGasDrag::setup(int) { update_forces(true); post_force(-1); }

void FixGasDrag::post_force(int vflag)
{
  if (vflag != -1) update_forces(update->ntimestep % every == 0);
  double **f = atom->f;
  const int nlocal = atom->nlocal;
  for (int i = 0; i < nlocal; i++)
    for (int d = 0; d < 3; d++) f[i][d] += state[i][C_F+d] + state[i][C_FP+d];
  if (nslice > 0 && vflag != -1 && update->ntimestep*update->dt >= slice_start) {
    const double dt = update->dt;
    for (int i = 0; i < nlocal; i++) {
      const int sl = (int) state[i][C_SLICE];
      if (sl < 0 || sl >= nslice) continue;
      for (int d = 0; d < 3; d++) impulse[3*sl+d] += state[i][C_F+d]*dt;
    }
  }
}

void FixGasDrag::post_run()
{
  if (nslice <= 0) return;
  std::vector<double> glob(impulse.size(), 0.0);
  MPI_Reduce(&impulse[0], &glob[0], (int) impulse.size(), MPI_DOUBLE, MPI_SUM, 0, world);
  if (comm->me != 0) return;
  std::string tmp = slice_file + ".tmp";
  FILE *fo = fopen(tmp.c_str(), "w");
  if (!fo) return;
  for (int sl = 0; sl < nslice; sl++)
    fprintf(fo, "%.17g %.17g %.17g\n", glob[3*sl], glob[3*sl+1], glob[3*sl+2]);
  fprintf(fo, "%.17g %.17g\n", slice_start, update->ntimestep*update->dt);
  fclose(fo);
  rename(tmp.c_str(), slice_file.c_str());
}

double FixGasDrag::compute_vector(int n) { return n == 0 ? n_updates : n_far; }

void FixGasDrag::grow_arrays(int nmax) { memory->grow(state, nmax, NCOL, "gas/drag:state"); }

void FixGasDrag::copy_arrays(int i, int j, int)
{
  for (int q = 0; q < NCOL; q++) state[j][q] = state[i][q];
}

int FixGasDrag::pack_exchange(int i, double *buf)
{
  for (int q = 0; q < NCOL; q++) buf[q] = state[i][q];
  return NCOL;
}

int FixGasDrag::unpack_exchange(int nlocal, double *buf)
{
  for (int q = 0; q < NCOL; q++) state[nlocal][q] = buf[q];
  return NCOL;
}

double FixGasDrag::memory_usage() { return (double) atom->nmax*NCOL*sizeof(double); }
