# launch.sh -- sourced by run.sh and run_wheel.sh: one way to start LIGGGHTS.
#
#   run_liggghts TAG PATTERN INPUT [extra liggghts args]
# runs $SIMDIR/INPUT in the current directory (stdbuf -o0, under timeout -s KILL $TIMEOUT since
# LIGGGHTS ignores SIGTERM; mpirun --allow-run-as-root -np $NP when NP > 1, with the
# OMPI_ALLOW_RUN_AS_ROOT variables set by the caller), with -var SIMDIR/SIZE, the extra args and
# $VARS; writes screen.txt and runtime.txt, echoes the last lines matching PATTERN, and fails
# (status 1) when LIGGGHTS fails or prints ERROR.  TAG prefixes the messages.
run_liggghts() {
  local tag="$1" pattern="$2" input="$3" t0 t1 rc=0; shift 3
  local cmd=(stdbuf -o0 "$LIGGGHTS" -in "$SIMDIR/$input" -log log.liggghts
             -var SIMDIR "$SIMDIR" -var SIZE "$SIZE" "$@")
  # shellcheck disable=SC2206
  [ -n "$VARS" ] && cmd+=($VARS)
  if [ "$NP" -gt 1 ]; then cmd=(mpirun --allow-run-as-root -np "$NP" "${cmd[@]}"); fi
  echo "$tag: in $(pwd): ${cmd[*]}"
  t0=$(date +%s.%N)
  timeout -s KILL "$TIMEOUT" "${cmd[@]}" > screen.txt 2>&1 || rc=$?
  t1=$(date +%s.%N)
  echo "$t0 $t1" | awk -v np="$NP" '{printf "%.1f s wall clock, NP=%s\n", $2-$1, np}' > runtime.txt
  echo "$tag: $input finished rc=$rc, $(cat runtime.txt)"
  grep -h -E "$pattern" screen.txt | tail -5 || true
  if [ $rc -ne 0 ] || grep -q "^ERROR" screen.txt; then
    echo "$tag: FAILED, see $(pwd)/screen.txt" >&2; tail -20 screen.txt >&2; return 1
  fi
}
