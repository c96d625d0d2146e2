// fix gas/drag: one-way coupled gas forces from a frozen CFD gas field (see .cpp).
#ifdef FIX_CLASS
FixStyle(gas/drag,FixGasDrag)
#else
#ifndef LMP_FIX_GAS_DRAG_H
#define LMP_FIX_GAS_DRAG_H

#include <random>
#include <string>
#include <vector>
#include "fix.h"

namespace LAMMPS_NS {

class FixGasDrag : public Fix {
 public:
  FixGasDrag(class LAMMPS *, int, char **);
  ~FixGasDrag();
  int setmask();
  void setup(int);
  void post_force(int);
  double compute_vector(int);
  void post_run();

  void grow_arrays(int);
  void copy_arrays(int, int, int);
  int pack_exchange(int, double *);
  int unpack_exchange(int, double *);
  double memory_usage();

 private:
  enum { C_TAG = 0, C_F, C_UP = 4, C_TEDDY = 7, C_FP = 8, C_SLICE = 11, NCOL = 12 };
  // tag, held drag (3), velocity fluctuation (3), eddy time left, held pressure force (3), slice
  double **state;

  // gas field (cell centres and values) with a uniform bin index of the centres
  int ncell;
  std::vector<double> xc, U, k, eps, gradp, slice;
  // two-way coupling output: drag impulse per coupling slice from time slice_start on
  int nslice;
  double slice_start;
  std::string slice_file;
  std::vector<double> impulse;
  double blo[3], bh, bh_request;
  int nb[3];
  std::vector<int> bstart, bitems;

  double rho_g, mu_g, phi, eddy_factor;
  double hl_A, hl_B, hl_C, hl_D;
  int every;
  bool dispersion, pgrad;
  std::mt19937_64 rng;
  std::normal_distribution<double> gauss;
  double n_updates, n_far;

  void load_field(const char *file);
  int nearest_cell(const double *x);
  void update_forces(bool all);
};

}  // namespace LAMMPS_NS

#endif
#endif
