#include "line_geometry.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

namespace attrition {

static inline double dot(const double *a, const double *b) { return a[0]*b[0] + a[1]*b[1] + a[2]*b[2]; }

bool LineGeometry::load(const std::string &file, std::string &err)
{
  std::ifstream in(file.c_str());
  if (!in) { err = "cannot open centreline table " + file; return false; }
  int nseg = 0;
  in >> nseg >> s_total;
  if (!in || nseg <= 0) { err = "bad header in centreline table " + file; return false; }
  seg.resize(nseg);
  for (int k = 0; k < nseg; k++) {
    Segment &g = seg[k];
    in >> g.kind >> g.s0 >> g.s1;
    if (g.kind == 0) {
      for (int d = 0; d < 3; d++) in >> g.a[d];
      for (int d = 0; d < 3; d++) in >> g.t[d];
    } else {
      for (int d = 0; d < 3; d++) in >> g.c[d];
      for (int d = 0; d < 3; d++) in >> g.e1[d];
      for (int d = 0; d < 3; d++) in >> g.e2[d];
      in >> g.R >> g.defl;
    }
    if (!in) { err = "bad segment line in centreline table " + file; return false; }
  }
  return true;
}

int LineGeometry::locate(const double *x, double &s_out, double &r_out) const
{
  int best = -1;
  double bestd2 = 1e300, bests = 0.0;
  const int nseg = (int) seg.size();
  for (int k = 0; k < nseg; k++) {
    const Segment &g = seg[k];
    double p[3], s, L = g.s1 - g.s0;
    if (g.kind == 0) {
      double q[3] = {x[0]-g.a[0], x[1]-g.a[1], x[2]-g.a[2]};
      double u = dot(q, g.t), uc = u;
      // extrapolate before the inlet and after the outlet
      if (!(k == 0 && u < 0.0) && !(k == nseg-1 && u > L)) uc = std::min(std::max(u, 0.0), L);
      for (int d = 0; d < 3; d++) p[d] = g.a[d] + uc*g.t[d];
      s = g.s0 + uc;
    } else {
      double q[3] = {x[0]-g.c[0], x[1]-g.c[1], x[2]-g.c[2]};
      double phi = std::atan2(dot(q, g.e2), dot(q, g.e1));
      if (phi < 0.0 || phi > g.defl) {
        // outside the bend's angular range: nearest end
        double d0 = std::fabs(phi), d1 = std::fabs(phi - g.defl);
        if (phi < 0.0) d1 = std::min(d1, std::fabs(phi + 2*M_PI - g.defl));
        phi = (d0 <= d1) ? 0.0 : g.defl;
      }
      double cp = std::cos(phi), sp = std::sin(phi);
      for (int d = 0; d < 3; d++) p[d] = g.c[d] + g.R*(cp*g.e1[d] + sp*g.e2[d]);
      s = g.s0 + g.R*phi;
    }
    double dx = x[0]-p[0], dy = x[1]-p[1], dz = x[2]-p[2];
    double d2 = dx*dx + dy*dy + dz*dz;
    if (d2 < bestd2) { bestd2 = d2; best = k; bests = s; }
  }
  s_out = bests;
  r_out = std::sqrt(bestd2);
  return best;
}

bool TriangleGrid::load(const std::string &file, double inflate, std::string &err)
{
  std::ifstream in(file.c_str());
  if (!in) { err = "cannot open wall triangle table " + file; return false; }
  int ntri = 0;
  in >> ntri >> nseg_mesh;
  if (!in || ntri <= 0) { err = "bad header in wall triangle table " + file; return false; }
  tri.resize(9*(size_t)ntri);
  tseg.resize(ntri);
  double bl[3] = {1e300, 1e300, 1e300}, bh[3] = {-1e300, -1e300, -1e300};
  double edge_sum = 0.0;
  for (int t = 0; t < ntri; t++) {
    in >> tseg[t];
    for (int k = 0; k < 9; k++) in >> tri[9*t+k];
    if (!in) { err = "bad triangle line in " + file; return false; }
    for (int v = 0; v < 3; v++)
      for (int d = 0; d < 3; d++) {
        bl[d] = std::min(bl[d], tri[9*t+3*v+d]);
        bh[d] = std::max(bh[d], tri[9*t+3*v+d]);
      }
    const double *a = &tri[9*t], *b = a+3;
    edge_sum += std::sqrt((a[0]-b[0])*(a[0]-b[0]) + (a[1]-b[1])*(a[1]-b[1]) + (a[2]-b[2])*(a[2]-b[2]));
  }
  tnorm.resize(3*(size_t)ntri);
  for (int t = 0; t < ntri; t++) {
    const double *a = &tri[9*t], *b = a+3, *c = a+6;
    double u[3] = {b[0]-a[0], b[1]-a[1], b[2]-a[2]}, v[3] = {c[0]-a[0], c[1]-a[1], c[2]-a[2]};
    double n[3] = {u[1]*v[2]-u[2]*v[1], u[2]*v[0]-u[0]*v[2], u[0]*v[1]-u[1]*v[0]};
    double nn = std::sqrt(n[0]*n[0] + n[1]*n[1] + n[2]*n[2]);
    for (int d = 0; d < 3; d++) tnorm[3*t+d] = nn > 0.0 ? n[d]/nn : 0.0;
  }
  // cell size: about the particle reach (a cell lists only triangles within reach of it)
  (void) edge_sum;
  h = 2.0*inflate;
  for (int d = 0; d < 3; d++) { lo[d] = bl[d] - inflate - h; }
  for (;;) {
    double ncell = 1.0;
    for (int d = 0; d < 3; d++) { n[d] = (int) std::ceil((bh[d] + inflate + h - lo[d])/h) + 1; ncell *= n[d]; }
    if (ncell < 4e6) break;
    h *= 1.25;
  }
  const size_t ncell = (size_t) n[0]*n[1]*n[2];
  std::vector<int> count(ncell + 1, 0);
  for (int pass = 0; pass < 2; pass++) {
    if (pass == 1) {
      start.assign(ncell + 1, 0);
      for (size_t c = 0; c < ncell; c++) start[c+1] = start[c] + count[c];
      items.resize(start[ncell]);
      std::fill(count.begin(), count.end(), 0);
    }
    for (int t = 0; t < ntri; t++) {
      int ilo[3], ihi[3];
      for (int d = 0; d < 3; d++) {
        double mn = std::min(std::min(tri[9*t+d], tri[9*t+3+d]), tri[9*t+6+d]) - inflate;
        double mx = std::max(std::max(tri[9*t+d], tri[9*t+3+d]), tri[9*t+6+d]) + inflate;
        ilo[d] = (int) std::floor((mn - lo[d])/h);
        ihi[d] = (int) std::floor((mx - lo[d])/h);
      }
      const double *ta = &tri[9*t];
      const double reach = inflate + 0.8660254037844387*h;  // + half the cell diagonal
      for (int i = ilo[0]; i <= ihi[0]; i++)
        for (int j = ilo[1]; j <= ihi[1]; j++)
          for (int k = ilo[2]; k <= ihi[2]; k++) {
            // keep the triangle only if it comes within reach of the cell
            double cc[3] = {lo[0] + (i + 0.5)*h, lo[1] + (j + 0.5)*h, lo[2] + (k + 0.5)*h}, q[3];
            closest_point_triangle(cc, ta, ta+3, ta+6, q);
            double dx = cc[0]-q[0], dy = cc[1]-q[1], dz = cc[2]-q[2];
            if (dx*dx + dy*dy + dz*dz > reach*reach) continue;
            size_t c = ((size_t) i*n[1] + j)*n[2] + k;
            if (pass == 0) count[c]++;
            else items[start[c] + count[c]++] = t;
          }
    }
  }
  return true;
}

int TriangleGrid::near(const double *x, const int *&list) const
{
  int idx[3];
  for (int d = 0; d < 3; d++) {
    double f = (x[d] - lo[d])/h;
    if (!(f >= 0.0) || f >= n[d]) return 0;
    idx[d] = (int) f;
  }
  size_t c = ((size_t) idx[0]*n[1] + idx[1])*n[2] + idx[2];
  list = items.empty() ? 0 : &items[0] + start[c];
  return start[c+1] - start[c];
}

void closest_point_triangle(const double *p, const double *a, const double *b, const double *c,
                            double *q)
{
  double ab[3], ac[3], ap[3], bp[3], cp[3];
  for (int d = 0; d < 3; d++) {
    ab[d] = b[d]-a[d]; ac[d] = c[d]-a[d]; ap[d] = p[d]-a[d];
    bp[d] = p[d]-b[d]; cp[d] = p[d]-c[d];
  }
  double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0.0 && d2 <= 0.0) { for (int d = 0; d < 3; d++) q[d] = a[d]; return; }
  double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0.0 && d4 <= d3) { for (int d = 0; d < 3; d++) q[d] = b[d]; return; }
  double vc = d1*d4 - d3*d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    double v = d1/(d1 - d3);
    for (int d = 0; d < 3; d++) q[d] = a[d] + v*ab[d];
    return;
  }
  double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0.0 && d5 <= d6) { for (int d = 0; d < 3; d++) q[d] = c[d]; return; }
  double vb = d5*d2 - d1*d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    double w = d2/(d2 - d6);
    for (int d = 0; d < 3; d++) q[d] = a[d] + w*ac[d];
    return;
  }
  double va = d3*d6 - d5*d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    double w = (d4 - d3)/((d4 - d3) + (d5 - d6));
    for (int d = 0; d < 3; d++) q[d] = b[d] + w*(c[d] - b[d]);
    return;
  }
  double denom = 1.0/(va + vb + vc);
  double v = vb*denom, w = vc*denom;
  for (int d = 0; d < 3; d++) q[d] = a[d] + ab[d]*v + ac[d]*w;
}

}  // namespace attrition
