#!/usr/bin/env bash
# tools/vcan/run-tier.sh PYTHON [PYTEST-ARGS...] -- the SocketCAN test tier (make test-vcan).
#
# Runs `pytest -m vcan tests/vcan` on a real SocketCAN vcan0 and returns pytest's exit status
# (tests/vcan/test_bench_examples_vcan.py runs examples/test_bench_examples.py, unchanged,
# against `hil ecu` as a second process with --hil-interface socketcan --hil-channel vcan0):
#   - directly, when this kernel has CAN (a socket(AF_CAN) probe) and vcan0 is up, or can be
#     brought up here (root, or sudo without a password);
#   - otherwise inside a throw-away qemu VM whose kernel has vcan: the recipe in
#     ../shared/vcan-vm/run-in-vcan-vm.sh (or $VCAN_VM_SCRIPT), which installs qemu,
#     can-utils ... through apt itself. Code there runs 30-40x slower (no KVM), hence one VM
#     call for the whole tier and a slowed simulation clock (VCAN_SPEED, default 0.03 there).
#
# Environment: VCAN_MODE=auto|direct|vm (default auto), MHEV_HIL_KERNEL (the plant kernel,
# default python in the VM), VCAN_SPEED, VCAN_BENCH_SPEED (the
# bench examples' run, default VCAN_SPEED), VCAN_BENCH_EXAMPLES=0 (skip it),
# VCAN_VM_SCRIPT,
# VCAN_VM_TIMEOUT (s, whole VM run incl. boot, default 2400), VCAN_ARTIFACTS (default
# build/vcan: candump log, frame logs, trace, report.json).
# Exit status: pytest's; 124 VM timeout; 125 VM could not be set up; 2 usage/setup error.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd -P)
cd "$ROOT"
[ $# -ge 1 ] || { echo "usage: $0 PYTHON [PYTEST-ARGS...]" >&2; exit 2; }
PY=$1
shift
case $PY in /*) ;; *) PY=$ROOT/$PY ;; esac
[ -x "$PY" ] || { echo "test-vcan: no interpreter $PY (run make test first)" >&2; exit 2; }
# The venv's python must be a symlink to a real interpreter, not a pyenv shim script (a shim
# costs 4-5 s per start in the VM). It is called through the venv path itself, which is what
# makes it use the venv; its target is checked here.
REAL=$(realpath "$PY")
if [ "$(head -c 4 "$REAL" | od -An -c | tr -d ' ')" != '177ELF' ]; then
    echo "test-vcan: warning: $PY resolves to $REAL, not an ELF interpreter (a shim?)" >&2
fi

MODE=${VCAN_MODE:-auto}
CHANNEL=${VCAN_CHANNEL:-vcan0}
SUDO=
[ "$(id -u)" = 0 ] || SUDO="sudo -n"
export VCAN_ARTIFACTS=${VCAN_ARTIFACTS:-$ROOT/build/vcan}
export VCAN_REQUIRED=1                    # a missing vcan0 fails the tier, never skips it
export PYTEST_DISABLE_PLUGIN_AUTOLOAD=1   # pytest start-up takes 15 s in the VM otherwise
[ -z "${VCAN_BENCH_SPEED:-}" ] || export VCAN_BENCH_SPEED
[ -z "${VCAN_BENCH_EXAMPLES:-}" ] || export VCAN_BENCH_EXAMPLES
PYTEST=("$PY" -m pytest -p pytest_timeout -p hil.bench.pytest_plugin -p no:cacheprovider -q -m vcan \
    tests/vcan "$@")

kernel_has_can() {
    "$PY" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' \
        2>/dev/null
}

vcan_up() {
    ip link show "$CHANNEL" 2>/dev/null | grep -q '[<,]UP[,>]'
}

bring_up_vcan() { # quietly; fails without root / passwordless sudo
    { $SUDO modprobe vcan && { ip link show "$CHANNEL" >/dev/null 2>&1 \
        || $SUDO ip link add dev "$CHANNEL" type vcan; } \
        && $SUDO ip link set up "$CHANNEL"; } >/dev/null 2>&1
}

ensure_can_utils() {
    command -v candump >/dev/null && command -v cansend >/dev/null && return 0
    echo "test-vcan: installing can-utils" >&2
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends can-utils \
        >/dev/null || { $SUDO apt-get -q update >/dev/null \
        && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends \
            can-utils >/dev/null; }
}

if [ "$MODE" = auto ]; then
    MODE=vm
    if kernel_has_can && { vcan_up || bring_up_vcan; }; then
        MODE=direct
    fi
fi

mkdir -p "$VCAN_ARTIFACTS"
# timing figures depend on what else this machine runs (the VM's one vCPU is one host thread)
VCAN_HOST_LOAD="$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null) on $(nproc 2>/dev/null) CPUs"
export VCAN_HOST_LOAD
echo "test-vcan: host load average $VCAN_HOST_LOAD" >&2
START=$(date +%s)
rc=0
case $MODE in
    direct)
        vcan_up || bring_up_vcan || {
            echo "test-vcan: $CHANNEL is not up and cannot be brought up here; see README," \
                 "'SocketCAN: vcan0 and real adapters'" >&2; exit 2; }
        ensure_can_utils || { echo "test-vcan: can-utils missing and not installable" >&2; exit 2; }
        echo "test-vcan: $CHANNEL is up on this kernel: running the tier directly" >&2
        "${PYTEST[@]}" || rc=$?
        ;;
    vm)
        VM=${VCAN_VM_SCRIPT:-$ROOT/../shared/vcan-vm/run-in-vcan-vm.sh}
        [ -x "$VM" ] || {
            echo "test-vcan: this kernel has no usable $CHANNEL and the VM recipe $VM is" \
                 "missing (set VCAN_VM_SCRIPT, or bring up vcan0: README," \
                 "'SocketCAN: vcan0 and real adapters')" >&2; exit 2; }
        echo "test-vcan: no usable $CHANNEL on this kernel: running the tier in a VM ($VM)" >&2
        # numba's first compilation of the plant kernel takes minutes under emulation (its
        # on-disk cache is per CPU model, the host's does not apply): the Python kernel there
        export MHEV_HIL_KERNEL=${MHEV_HIL_KERNEL:-python}
        "$VM" --timeout "${VCAN_VM_TIMEOUT:-2400}" --workdir "$ROOT" --ifaces "$CHANNEL" \
            -- "${PYTEST[@]}" || rc=$?
        ;;
    *)
        echo "test-vcan: VCAN_MODE must be auto, direct or vm (got '$MODE')" >&2; exit 2 ;;
esac
echo "test-vcan: $MODE, exit status $rc, $(( $(date +%s) - START )) s wall" \
     "(artifacts in ${VCAN_ARTIFACTS#"$ROOT"/})" >&2
exit "$rc"
