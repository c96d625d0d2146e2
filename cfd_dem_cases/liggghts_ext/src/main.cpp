// liggghts-attrition: the stock LIGGGHTS 3.8 library plus the fix styles of this project.
//
// The stock `liggghts` binary cannot load new styles, so this small driver creates a LAMMPS
// instance, adds our fix creators to Modify's style map and then runs the input script
// exactly like the stock main(). Modify::fix_map is private; it is reached with the
// standard-conforming explicit-instantiation access idiom (access checks do not apply to
// the template arguments of an explicit instantiation, [temp.explicit]).
#include <mpi.h>
#include <map>
#include <string>

#include "lammps.h"
#include "input.h"
#include "modify.h"

#include "fix_attrition_log.h"
#include "fix_gas_drag.h"

using namespace LAMMPS_NS;

namespace {

typedef Fix *(*FixCreatorFn)(LAMMPS *, int, char **);
typedef std::map<std::string, FixCreatorFn> FixMap;

// tag type naming the private member and its type
struct ModifyFixMapTag { typedef FixMap *Modify::*type; };

template <typename Tag, typename Tag::type Member>
struct MemberRobber {
  friend typename Tag::type member_of(Tag) { return Member; }
};
typename ModifyFixMapTag::type member_of(ModifyFixMapTag);
template struct MemberRobber<ModifyFixMapTag, &Modify::fix_map>;

template <class T>
Fix *create_fix(LAMMPS *lmp, int narg, char **arg) { return new T(lmp, narg, arg); }

void register_styles(LAMMPS *lmp)
{
  FixMap *map = lmp->modify->*member_of(ModifyFixMapTag());
  (*map)["attrition/log"] = &create_fix<FixAttritionLog>;
  (*map)["gas/drag"] = &create_fix<FixGasDrag>;
}

}  // namespace

int main(int argc, char **argv)
{
  MPI_Init(&argc, &argv);
  LAMMPS *lmp = new LAMMPS(argc, argv, MPI_COMM_WORLD);
  register_styles(lmp);
  lmp->input->file();
  delete lmp;
  MPI_Finalize();
  return 0;
}
