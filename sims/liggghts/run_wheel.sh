#!/bin/bash
# run_wheel.sh -- the vehicle-on-soil test (thesis §3.2): soil bed, then the driven wheel.
#
#   sims/liggghts/run_wheel.sh bed|wheel [SIZE=small|full|thesis] [OUT=dir] [BED=dir] [NP=n]
#                              [TIMEOUT=seconds] [VARS="-var NAME value ..."]
#
#   bed    make the pre-stressed soil bed (in.soil_bed) in OUT
#          (default <repo>/runs/samples/soil_bed_<SIZE>)
#   wheel  drive the wheel over the bed in BED (default <repo>/runs/samples/soil_bed_<SIZE>,
#          made first if BED/sample.restart is missing) into OUT (default <repo>/runs/wheel_<SIZE>)
#   SIZE   small (default, ~550 spheres) | full (~33 k spheres, tyre scaled by 0.5) |
#          thesis (~123 k spheres, the thesis' tyre and load); inc/wheel_size_<SIZE>.in
#   NP     MPI ranks (default 1; >1 uses mpirun, root-safe)
#   VARS   LIGGGHTS index-variable overrides; the geometry ones (LX LY HBED PHIBED PHI0 RW WW
#          TREAD NLUG) are passed to make_wheel.py too.  This script does not check what an
#          existing bed was made from; pipelines/wheel.py does (BED/pipeline_bed.json) and
#          makes it again when that differs.
#
# Conventions as run.sh: each run directory gets meshes/ (make_wheel.py), post/, log.liggghts,
# screen.txt (stdout + stderr) and runtime.txt; LIGGGHTS runs as stdbuf -o0 under
# timeout -s KILL; MPI as root via OMPI_ALLOW_RUN_AS_ROOT(_CONFIRM)=1.
set -euo pipefail
SIMDIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$SIMDIR/../.." && pwd)"
WHAT="${1:?usage: run_wheel.sh bed|wheel [SIZE=small|full|thesis] [OUT=dir] [BED=dir] [NP=n] [TIMEOUT=s] [VARS=...]}"; shift
SIZE=small; OUT=""; BED=""; NP=1; TIMEOUT=86400; VARS=""
for kv in "$@"; do
  case "$kv" in
    SIZE=*|OUT=*|BED=*|NP=*|TIMEOUT=*|VARS=*) eval "${kv%%=*}=\"\${kv#*=}\"" ;;
    *) echo "run_wheel.sh: unknown argument '$kv'" >&2; exit 2 ;;
  esac
done
case "$SIZE" in small|full|thesis) ;; *) echo "run_wheel.sh: SIZE must be small, full or thesis" >&2; exit 2 ;; esac
LIGGGHTS="${LIGGGHTS:-liggghts}"
PY="${PYTHON:-python3}"
SIZEFILE="$SIMDIR/inc/wheel_size_$SIZE.in"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

val() {   # val NAME: -var NAME v in VARS wins over the size file
  local re="-var $1 ([^ ]+)"
  if [[ " $VARS " =~ $re ]]; then echo "${BASH_REMATCH[1]}"; return; fi
  sed -n "s/^variable $1 *index *\([^ #]*\).*/\1/p" "$SIZEFILE" | head -1
}

# shellcheck source=launch.sh
source "$SIMDIR/launch.sh"
launch() {   # launch INPUT [extra liggghts args]  (in the current directory)
  run_liggghts run_wheel.sh "^(BED|WHEEL|ERROR)" "$@"
}

make_bed() {   # make_bed DIR
  local dir="$1"
  mkdir -p "$dir/post" "$dir/meshes"
  ( cd "$dir"
    rm -f sample.restart sample.dump sample.walls post/bed.txt
    "$PY" "$SIMDIR/make_wheel.py" bed meshes --lx "$(val LX)" --ly "$(val LY)" --hbed "$(val HBED)" \
        --phibed "$(val PHIBED)" --phi0 "$(val PHI0)" --rw "$(val RW)"
    launch in.soil_bed )
}

BED="${BED:-$ROOT/runs/samples/soil_bed_$SIZE}"
case "$WHAT" in
  bed)
    make_bed "${OUT:-$BED}" ;;
  wheel)
    if [ ! -f "$BED/sample.restart" ]; then
      echo "run_wheel.sh: bed $BED missing, creating it"; make_bed "$BED"
    fi
    BED="$(cd "$BED" && pwd)"
    OUT="${OUT:-$ROOT/runs/wheel_$SIZE}"
    mkdir -p "$OUT/post" "$OUT/meshes"
    OUT="$(cd "$OUT" && pwd)"
    rm -f "$OUT"/post/*.dump "$OUT"/post/wheel.txt
    ( cd "$OUT" && "$PY" "$SIMDIR/make_wheel.py" wheel meshes --sample "$BED" --rw "$(val RW)" \
          --ww "$(val WW)" --tread "$(val TREAD)" --nlug "$(val NLUG)" \
      && launch in.wheel -var SAMPLEDIR "$BED" ) ;;
  *) echo "run_wheel.sh: unknown step '$WHAT' (bed or wheel)" >&2; exit 2 ;;
esac
