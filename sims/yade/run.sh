#!/bin/bash
# run.sh -- run one YADE sample or test from any working directory (mirrors sims/liggghts/run.sh).
#
#   sims/yade/run.sh TEST [SIZE=small|full] [SAMPLE=random|cubic|liggghts] [OUT=dir]
#                    [TIMEOUT=seconds] [VARS="NAME=value ..."] [SAMPLES=dir] [SRC=dir]
#
#   TEST   sample_random | sample_cubic | sample_liggghts | iso | gravity | triax | shear
#   SIZE   small (default, a few hundred particles) | full (thesis size)
#   SAMPLE sample used by a test: random (default) | cubic | liggghts (a LIGGGHTS sample
#          converted by 'sample_liggghts': the identical packing, for cross-engine comparisons)
#   SRC    sample_liggghts only: the LIGGGHTS sample directory (default
#          <repo>/runs/samples/random_<SIZE>, i.e. sims/liggghts/run.sh sample_random)
#   OUT    run directory (default <repo>/runs/yade/<TEST>_<SAMPLE>_<SIZE>; samples:
#          <repo>/runs/yade/samples/<sample>_<SIZE>); SAMPLES=dir overrides the samples folder
#   VARS   parameter overrides, e.g. VARS="DUMPEVERY=400 THOLD=0.2" (the scripts read them from
#          the environment; every parameter used is written to run.json).  The LIGGGHTS form
#          VARS="-var DUMPEVERY 400 -var THOLD 0.2" is accepted too (same names).
#   NP     accepted for compatibility with sims/liggghts/run.sh and ignored: YADE runs one thread
#
# A test first creates its sample if <samples>/<sample>_<SIZE>/sample.npz is missing.  Each run
# directory gets post/ (frame_<step>.npz, walls.txt, ...), screen.txt (stdout + stderr),
# runtime.txt (wall-clock seconds) and run.json.  YADE runs as 'yade -n -x SCRIPT' (headless,
# one thread: -j2 gives no speed-up here and makes runs non-deterministic) under
# timeout -s KILL.
set -euo pipefail
SIMDIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$SIMDIR/../.." && pwd)"
TEST="${1:?usage: run.sh TEST [SIZE=small|full] [SAMPLE=random|cubic] [OUT=dir] [VARS=...]}"; shift
SIZE=small; SAMPLE=random; OUT=""; TIMEOUT=86400; VARS=""; SRC=""; NP=1
SAMPLES="${SAMPLES:-$ROOT/runs/yade/samples}"
for kv in "$@"; do
  case "$kv" in
    SIZE=*|SAMPLE=*|OUT=*|TIMEOUT=*|VARS=*|SAMPLES=*|SRC=*|NP=*) eval "${kv%%=*}=\"\${kv#*=}\"" ;;
    *) echo "run.sh: unknown argument '$kv'" >&2; exit 2 ;;
  esac
done
case "$SIZE" in small|full) ;; *) echo "run.sh: SIZE must be small or full" >&2; exit 2 ;; esac
case "$SAMPLE" in random|cubic|liggghts) ;; *) echo "run.sh: SAMPLE must be random, cubic or liggghts" >&2; exit 2 ;; esac
[ "$NP" != 1 ] && echo "run.sh: NP=$NP ignored (YADE runs one thread: -j2 is not faster here and not deterministic)"
YADE="${YADE:-yade}"
if ! command -v "$YADE" >/dev/null 2>&1; then
  echo "run.sh: '$YADE' not found (Debian package yade, or set YADE=/path/to/yade)" >&2; exit 127
fi

launch() {   # launch SCRIPT  (in the current directory; VARS are exported to it)
  local script="$1" t0 t1 rc=0 kv
  local envs=(SIZE="$SIZE" OUT="$(pwd)")
  [ -n "${SAMPLEDIR:-}" ] && envs+=(SAMPLEDIR="$SAMPLEDIR")
  [ -n "${SRC:-}" ] && envs+=(SRC="$SRC")
  # shellcheck disable=SC2206
  local toks=($VARS) k=0
  while [ $k -lt ${#toks[@]} ]; do
    kv="${toks[$k]}"
    if [ "$kv" = "-var" ] && [ $((k + 2)) -lt ${#toks[@]} ]; then
      envs+=("${toks[$((k + 1))]}=${toks[$((k + 2))]}"); k=$((k + 3)); continue
    fi
    case "$kv" in
      [A-Z]*=*) envs+=("$kv") ;;
      *) echo "run.sh: VARS entry '$kv' is not NAME=value (or -var NAME value)" >&2; return 2 ;;
    esac
    k=$((k + 1))
  done
  echo "run.sh: in $(pwd): ${envs[*]} $YADE -n -x $SIMDIR/$script"
  t0=$(date +%s.%N)
  env "${envs[@]}" timeout -s KILL "$TIMEOUT" "$YADE" -n -x "$SIMDIR/$script" > screen.txt 2>&1 || rc=$?
  t1=$(date +%s.%N)
  echo "$t0 $t1" | awk '{printf "%.1f s wall clock\n", $2-$1}' > runtime.txt
  echo "run.sh: $script finished rc=$rc, $(cat runtime.txt)"
  grep -h -E "^(SAMPLE|ERROR|TEST|TIMING)" screen.txt | tail -6 || true
  if [ $rc -ne 0 ] || grep -q -E "^(ERROR|Traceback)" screen.txt; then
    echo "run.sh: FAILED, see $(pwd)/screen.txt" >&2; tail -20 screen.txt >&2; return 1
  fi
}

make_sample() {   # make_sample random|cubic|liggghts DIR
  local kind="$1" dir="$2"
  if [ "$kind" = liggghts ]; then
    SRC="${SRC:-$ROOT/runs/samples/random_$SIZE}"
    if [ ! -f "$SRC/sample.dump" ]; then
      echo "run.sh: $SRC/sample.dump missing (make it with sims/liggghts/run.sh sample_random SIZE=$SIZE)" >&2
      return 1
    fi
    SRC="$(cd "$SRC" && pwd)"
  fi
  mkdir -p "$dir/post"
  ( cd "$dir" && launch "sample_$kind.py" )
}

case "$TEST" in
  sample_random|sample_cubic|sample_liggghts)
    kind="${TEST#sample_}"
    OUT="${OUT:-$SAMPLES/${kind}_$SIZE}"
    make_sample "$kind" "$OUT" ;;
  iso|gravity|triax|shear)
    SAMPLEDIR="$SAMPLES/${SAMPLE}_$SIZE"
    if [ ! -f "$SAMPLEDIR/sample.npz" ]; then
      echo "run.sh: sample $SAMPLEDIR missing, creating it"
      VARS_SAVED="$VARS"; VARS=""; make_sample "$SAMPLE" "$SAMPLEDIR"; VARS="$VARS_SAVED"
    fi
    SAMPLEDIR="$(cd "$SAMPLEDIR" && pwd)"
    OUT="${OUT:-$ROOT/runs/yade/${TEST}_${SAMPLE}_$SIZE}"
    mkdir -p "$OUT/post"
    OUT="$(cd "$OUT" && pwd)"
    rm -f "$OUT"/post/frame_*.npz "$OUT"/post/walls.txt "$OUT"/post/shear.txt
    ( cd "$OUT" && launch "$TEST.py" ) ;;
  *) echo "run.sh: unknown test '$TEST'" >&2; exit 2 ;;
esac
