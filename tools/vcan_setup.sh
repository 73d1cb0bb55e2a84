#!/usr/bin/env bash
# Set up a virtual SocketCAN interface vcanN (default N=0) and bring it up.
#
# Usage: tools/vcan_setup.sh [N]
#
# For Linux hosts whose kernel has vcan support (module vcan.ko or built in).
# Needs root (CAP_NET_ADMIN). Idempotent: running it again on an interface
# that is already a vcan and up changes nothing. Prints what it did.
#
# Exit status: 0 vcanN exists and is up; 1 error (not root, an existing vcanN
# that is not a vcan, ip failed); 2 usage error; 3 the kernel has no vcan
# support (neither modprobe vcan nor "ip link add ... type vcan" worked).
set -u

log() { printf 'vcan_setup: %s\n' "$*"; }
die() { local rc=$1; shift; printf 'vcan_setup: error: %s\n' "$*" >&2; exit "$rc"; }

case "${1:-}" in
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
[ $# -le 1 ] || die 2 "usage: $0 [N]"
n=${1:-0}
case "$n" in
    ''|*[!0-9]*) die 2 "instance number must be a non-negative integer, got '$n'" ;;
esac
ifname="vcan$n"

command -v ip >/dev/null 2>&1 || die 1 "'ip' not found (install iproute2)"
if [ "$(id -u)" -ne 0 ]; then
    die 1 "must run as root (needs CAP_NET_ADMIN); try: sudo $0 $n"
fi

# The module: load it unless it is loaded already (or vcan is built in).
if [ -d /sys/module/vcan ]; then
    log "module vcan already loaded"
elif command -v modprobe >/dev/null 2>&1 && modprobe vcan 2>/dev/null; then
    log "loaded module vcan (modprobe vcan)"
else
    log "warning: 'modprobe vcan' failed; trying anyway in case vcan is built in"
fi

if ip link show dev "$ifname" >/dev/null 2>&1; then
    if ! ip -d link show dev "$ifname" | grep -qw vcan; then
        die 1 "$ifname exists but is not a vcan interface: $(ip -d link show dev "$ifname" | tr '\n' ' ')"
    fi
    log "$ifname already exists"
else
    if ! err=$(ip link add dev "$ifname" type vcan 2>&1); then
        case "$err" in
            *"Unknown device type"*|*"not supported"*)
                die 3 "kernel has no vcan support: ip link add dev $ifname type vcan: $err" ;;
            *)  die 1 "ip link add dev $ifname type vcan failed: $err" ;;
        esac
    fi
    log "created $ifname (ip link add dev $ifname type vcan)"
fi

if ip link show dev "$ifname" | head -n1 | grep -q '[<,]UP[,>]'; then
    log "$ifname already up"
else
    err=$(ip link set up dev "$ifname" 2>&1) || die 1 "ip link set up dev $ifname failed: $err"
    log "brought $ifname up (ip link set up dev $ifname)"
fi
log "ready: $(ip link show dev "$ifname" | head -n1)"
