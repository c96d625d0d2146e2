// Pipe centreline locator and triangle grid used by fix attrition/log.
// The centreline table and the wall triangles are written by cfd_dem_cases/dem.py.
#ifndef ATTRITION_LINE_GEOMETRY_H
#define ATTRITION_LINE_GEOMETRY_H

#include <string>
#include <vector>

namespace attrition {

struct Segment {
  int kind;            // 0 straight, 1 bend
  double s0, s1;       // arc length at start / end (m)
  double a[3], t[3];   // straight: start point, unit tangent
  double c[3], e1[3], e2[3], R, defl;  // bend: centre, in-plane basis, radius, deflection (rad)
};

// Centreline of the conveying line: nearest centreline point of a position.
class LineGeometry {
 public:
  std::vector<Segment> seg;
  double s_total;
  bool load(const std::string &file, std::string &err);
  // nearest segment, arc length s (extrapolated before the inlet / after the outlet)
  // and distance r from the centreline
  int locate(const double *x, double &s, double &r) const;
};

// Uniform grid of wall triangles, each tagged with the index of its segment mesh.
class TriangleGrid {
 public:
  std::vector<double> tri;   // 9 per triangle
  std::vector<int> tseg;     // segment index per triangle
  std::vector<double> tnorm; // unit normal per triangle (3 per triangle), for a quick plane test
  int nseg_mesh;
  double lo[3], h;
  int n[3];
  std::vector<int> start, items;  // CSR: cell -> triangles
  bool load(const std::string &file, double inflate, std::string &err);
  // triangles near the point (within `inflate` of the cell); returns count, sets pointer
  int near(const double *x, const int *&list) const;
};

// closest point on triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5)
void closest_point_triangle(const double *p, const double *a, const double *b, const double *c,
                            double *q);

}  // namespace attrition

#endif
