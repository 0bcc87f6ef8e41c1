#!/bin/bash
# run.sh -- run one LIGGGHTS sample or test from any working directory.
#
#   sims/liggghts/run.sh TEST [SIZE=small|full] [SAMPLE=random|cubic] [OUT=dir] [NP=n]
#                        [TIMEOUT=seconds] [VARS="-var NAME value ..."]
#
#   TEST   sample_random | sample_cubic | iso | gravity | triax | shear
#   SIZE   small (default, a few hundred particles) | full (thesis size)
#   SAMPLE sample used by a test: random (default) | cubic
#   OUT    run directory (default <repo>/runs/<TEST>_<SAMPLE>_<SIZE>, samples:
#          <repo>/runs/samples/<sample>_<SIZE>); SAMPLES=dir overrides the samples folder
#   NP     MPI ranks (default 1; >1 uses mpirun, root-safe)
#   VARS   extra LIGGGHTS index-variable overrides, e.g. VARS="-var DUMPEVERY 400"; a sample
#          made on the way takes only "-var SEED n" from them (the packing's seed, a prime > 10000)
#
# A test first creates its sample if <samples>/<sample>_<SIZE>/sample.restart is missing.
# Each run directory gets meshes/ (make_meshes.py), post/, log.liggghts, screen.txt and
# runtime.txt (wall-clock seconds).  LIGGGHTS runs with stdbuf -o0 under timeout -s KILL
# (it ignores SIGTERM).
set -euo pipefail
SIMDIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$SIMDIR/../.." && pwd)"
TEST="${1:?usage: run.sh TEST [SIZE=small|full] [SAMPLE=random|cubic] [OUT=dir] [NP=n]}"; shift
SIZE=small; SAMPLE=random; OUT=""; NP=1; TIMEOUT=86400; VARS=""
MESH_ARGS="${MESH_ARGS:-}"   # extra make_meshes.py options (environment), e.g. "--ndiv 1 --offset 0.0123 0.0047"
SAMPLES="${SAMPLES:-$ROOT/runs/samples}"
for kv in "$@"; do
  case "$kv" in
    SIZE=*|SAMPLE=*|OUT=*|NP=*|TIMEOUT=*|VARS=*|SAMPLES=*) eval "${kv%%=*}=\"\${kv#*=}\"" ;;
    *) echo "run.sh: unknown argument '$kv'" >&2; exit 2 ;;
  esac
done
case "$SIZE" in small|full) ;; *) echo "run.sh: SIZE must be small or full" >&2; exit 2 ;; esac
LIGGGHTS="${LIGGGHTS:-liggghts}"
PY="${PYTHON:-python3}"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

# shellcheck source=launch.sh
source "$SIMDIR/launch.sh"
launch() {   # launch INPUT  (in the current directory)
  if [ -n "${SAMPLEDIR:-}" ]; then
    run_liggghts run.sh "^(SAMPLE|ERROR|TEST)" "$1" -var SAMPLEDIR "$SAMPLEDIR"
  else
    run_liggghts run.sh "^(SAMPLE|ERROR|TEST)" "$1"
  fi
}

make_sample() {   # make_sample random|cubic DIR
  local kind="$1" dir="$2" L n
  mkdir -p "$dir/post" "$dir/meshes"
  ( cd "$dir"
    if [ "$kind" = random ]; then
      n=$(sed -n 's/^variable NPART *index *\([0-9]*\).*/\1/p' "$SIMDIR/inc/size_$SIZE.in")
      phi=$(sed -n 's/^variable PHI0 *index *\([0-9.]*\).*/\1/p' "$SIMDIR/inc/size_$SIZE.in")
      # -var NPART/PHI0 overrides in VARS are honoured
      [[ "$VARS" =~ -var\ NPART\ ([0-9]+) ]] && n="${BASH_REMATCH[1]}"
      [[ "$VARS" =~ -var\ PHI0\ ([0-9.]+) ]] && phi="${BASH_REMATCH[1]}"
      L=$("$PY" "$SIMDIR/make_meshes.py" meshes --loose-half-box "$n" "$phi")
    else
      n=$(sed -n 's/^variable NCUBE *index *\([0-9]*\).*/\1/p' "$SIMDIR/inc/size_$SIZE.in")
      [[ "$VARS" =~ -var\ NCUBE\ ([0-9]+) ]] && n="${BASH_REMATCH[1]}"
      L=$(awk -v n="$n" 'BEGIN{printf "%.6f", n*0.02}')
    fi
    "$PY" "$SIMDIR/make_meshes.py" meshes --half-box "$L" $MESH_ARGS
    launch "in.sample_$kind" )
}

case "$TEST" in
  sample_random|sample_cubic)
    kind="${TEST#sample_}"
    OUT="${OUT:-$SAMPLES/${kind}_$SIZE}"
    make_sample "$kind" "$OUT" ;;
  iso|gravity|triax|shear)
    SAMPLEDIR="$SAMPLES/${SAMPLE}_$SIZE"
    if [ ! -f "$SAMPLEDIR/sample.restart" ]; then
      echo "run.sh: sample $SAMPLEDIR missing, creating it"
      # the sample takes only the packing's seed from VARS (the test's overrides are not its)
      VARS_SAVED="$VARS"; VARS=""
      [[ "$VARS_SAVED" =~ -var\ SEED\ ([0-9]+) ]] && VARS="-var SEED ${BASH_REMATCH[1]}"
      make_sample "$SAMPLE" "$SAMPLEDIR"; VARS="$VARS_SAVED"
    fi
    SAMPLEDIR="$(cd "$SAMPLEDIR" && pwd)"
    OUT="${OUT:-$ROOT/runs/${TEST}_${SAMPLE}_$SIZE}"
    mkdir -p "$OUT/post" "$OUT/meshes"
    OUT="$(cd "$OUT" && pwd)"
    rm -f "$OUT"/post/*.dump "$OUT"/post/walls.txt
    # meshes at the sample's final wall planes
    # shellcheck disable=SC2046
    ( cd "$OUT" && "$PY" "$SIMDIR/make_meshes.py" meshes --box $(cat "$SAMPLEDIR/sample.walls") \
      $MESH_ARGS && launch "in.$TEST" ) ;;
  *) echo "run.sh: unknown test '$TEST'" >&2; exit 2 ;;
esac
