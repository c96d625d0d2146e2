#!/usr/bin/env bash
# Build the LIGGGHTS extension (our fix styles + the `liggghts-attrition` executable) into
# cfd_dem_cases/liggghts_ext/build/. Idempotent: cmake/make only rebuild what changed.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
build="$here/build"
inc=/usr/include/liggghts
mkdir -p "$build/styles"

if [ ! -d "$inc" ] || ! ls /usr/lib/x86_64-linux-gnu/libliggghts.so* >/dev/null 2>&1; then
  echo "build.sh: LIGGGHTS headers ($inc) or libliggghts.so missing: install libliggghts-dev" >&2
  exit 1
fi

# Generate style_*.h: each is a list of #include of the headers that declare a style macro.
# (LIGGGHTS' Make.sh does the same at build time; the Debian dev package omits the result.)
gen() {  # gen <macro-regex> <output> [name-prefix]
  local macro="$1" out="$build/styles/$2" prefix="${3:-}" tmp
  tmp="$(mktemp)"
  for h in $(cd "$inc" && grep -l -E "^[[:space:]]*${macro}\(" ${prefix}*.h 2>/dev/null | sort); do
    case "$h" in style_*|contact_models.h|contact_model_constants.h) continue;; esac
    echo "#include \"$h\"" >> "$tmp"
  done
  if [ -f "$out" ] && cmp -s "$tmp" "$out"; then rm -f "$tmp"; else mv "$tmp" "$out"; fi
}
for s in Angle Atom Bond Command Compute Dihedral Dump Fix Improper Integrate KSpace Minimize Pair Reader Region; do
  lower="$(echo "$s" | tr 'A-Z' 'a-z')"
  gen "${s}Style" "style_${lower}.h"
done
gen "MeshModuleStyle" style_mesh_module.h
gen "MeshMoverStyle" style_mesh_mover.h
for m in normal tangential rolling cohesion surface; do
  upper="$(echo "$m" | tr 'a-z' 'A-Z')"
  gen "${upper}_MODEL" "style_${m}_model.h" "${m}_model_"
done
gen "SPHKernel" style_sph_kernel.h "sph_kernel_"
# style_contact_model.h is LIGGGHTS' whitelist of GRAN_MODEL(...) combinations to instantiate;
# we compile no granular styles of our own, so it stays empty
f="$build/styles/style_contact_model.h"
[ -f "$f" ] && [ ! -s "$f" ] || : > "$f"

cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release >"$build/cmake.log" 2>&1 || { cat "$build/cmake.log" >&2; exit 1; }
cmake --build "$build" -j 2 2>&1 | tail -n 20
test -x "$build/liggghts-attrition"
touch "$build/.built"
echo "built $build/liggghts-attrition"
