# Sourced by the ParaView tests: start_virtual_display WORK gives rendering a
# display where there is none. Xvfb (24-bit, for OpenGL) picks a free display
# number and writes it to fd 3 once it accepts connections (-displayfd): its
# socket appears before that, and a client that connects on the socket alone
# can be refused on a loaded machine. -noreset: by default the server resets
# when its last client leaves, and a test's next pvpython, connecting during
# that reset, was refused ("bad X server connection").
# The EXIT trap stops it, waits until it has exited (a server still shutting
# down when the next test's starts can unlink the new one's socket, whose
# display number it just freed: the next test then finds no server), and
# removes WORK. CTest runs the tests that use it one at a time (RESOURCE_LOCK).
# Exits 77 (CTest: skipped) where there is no display and no Xvfb.
stop_virtual_display() {
  kill "$virtual_display_pid" 2> /dev/null || true
  for _ in $(seq 100); do kill -0 "$virtual_display_pid" 2> /dev/null || break; sleep 0.1; done
  kill -9 "$virtual_display_pid" 2> /dev/null || true
  wait "$virtual_display_pid" 2> /dev/null || true
}
start_virtual_display() {
  virtual_display_work=$1
  [ -n "${DISPLAY:-}" ] && return 0
  command -v Xvfb > /dev/null || { echo "SKIP: no display and no Xvfb (apt-get install xvfb)"; exit 77; }
  trap 'stop_virtual_display; rm -rf "$virtual_display_work"' EXIT
  # Up to three tries: one whose display does not answer is stopped and
  # another started (xdpyinfo, x11-utils, checks where it is installed).
  for attempt in 1 2 3; do
    rm -f "$virtual_display_work/display"
    Xvfb -displayfd 3 -screen 0 1024x768x24 -nolisten tcp -noreset 3> "$virtual_display_work/display" \
      > "$virtual_display_work/xvfb.log" 2>&1 &
    virtual_display_pid=$!
    for _ in $(seq 300); do [ -s "$virtual_display_work/display" ] && break; sleep 0.1; done
    [ -s "$virtual_display_work/display" ] || {
      cat "$virtual_display_work/xvfb.log"
      echo "Xvfb did not start"
      exit 1
    }
    export DISPLAY=":$(tr -d '[:space:]' < "$virtual_display_work/display")"
    if ! command -v xdpyinfo > /dev/null || xdpyinfo > /dev/null 2>&1; then return 0; fi
    cat "$virtual_display_work/xvfb.log"
    echo "Xvfb (try $attempt) reported display $DISPLAY, which does not answer"
    stop_virtual_display
  done
  exit 1
}
