# Sourced by the ParaView tests: start_virtual_display WORK gives rendering a
# display where there is none. Xvfb (24-bit, for OpenGL) picks a free display
# number and writes it to fd 3 once it accepts connections (-displayfd): its
# socket appears before that, and a client that connects on the socket alone
# can be refused on a loaded machine. The EXIT trap stops it and removes WORK.
# Exits 77 (CTest: skipped) where there is no display and no Xvfb.
start_virtual_display() {
  virtual_display_work=$1
  [ -n "${DISPLAY:-}" ] && return 0
  command -v Xvfb > /dev/null || { echo "SKIP: no display and no Xvfb (apt-get install xvfb)"; exit 77; }
  Xvfb -displayfd 3 -screen 0 1024x768x24 -nolisten tcp 3> "$virtual_display_work/display" \
    > "$virtual_display_work/xvfb.log" 2>&1 &
  virtual_display_pid=$!
  trap 'kill "$virtual_display_pid" 2> /dev/null || true; rm -rf "$virtual_display_work"' EXIT
  for _ in $(seq 300); do [ -s "$virtual_display_work/display" ] && break; sleep 0.1; done
  [ -s "$virtual_display_work/display" ] || {
    cat "$virtual_display_work/xvfb.log"
    echo "Xvfb did not start"
    exit 1
  }
  export DISPLAY=":$(tr -d '[:space:]' < "$virtual_display_work/display")"
}
