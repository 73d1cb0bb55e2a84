#!/usr/bin/env bash
# Run a command inside a throw-away VM whose kernel has SocketCAN + vcan.
#
# Usage:
#   tools/vm_run.sh [--rwdir DIR]... -- COMMAND [ARG]...
#   tools/vm_run.sh --check      # exit 0 if a VM can be started, else 77
#   tools/vm_run.sh --install    # apt + pip install what the VM needs
#
# Boots the stock Debian kernel (package linux-image-amd64) under QEMU with
# virtme-ng ("vng"), software emulation only (--disable-kvm). The guest sees
# the host's root file system read-only (writes to /tmp, /etc, ... go to a
# throw-away overlay); each --rwdir DIR is shared read-write at the same path.
# Inside the guest, as root, it sets up vcan0 with tools/vcan_setup.sh, cds to
# the repository root and runs COMMAND. Exits with COMMAND's exit status.
#
# Exit status 77 (with a message on stderr) means no VM could be started
# (qemu, vng, busybox or a kernel with vcan.ko missing, or the VM died before
# running anything), so a test can skip with that reason.
#
# Environment knobs:
#   VM_KERNEL=/boot/vmlinuz-X  kernel to boot (default: newest /boot/vmlinuz-*
#                              whose /lib/modules/X has vcan.ko)
#   VM_CPUS=1  VM_MEMORY=2G    guest size (the host has only 2 cores)
#   VM_TIMEOUT=1800            seconds before the VM is killed (exit 124)
#   VM_VCAN="0"                vcan instance numbers to set up ("" for none)
#   VM_PASS_ENV="A B"          extra host variables to pass into the guest
#   VM_VNG_OPTS="..."          extra options for vng (word-split)
#   VM_QUIET=1                 do not print vm_run's own progress lines
set -u

VIRTME_NG_VERSION=1.42
APT_PACKAGES="qemu-system-x86 linux-image-amd64 busybox-static iproute2 kmod"
SKIP=77

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

say() { [ "${VM_QUIET:-0}" = 1 ] || printf 'vm_run: %s\n' "$*" >&2; }
skip() { printf 'vm_run: cannot start a VM: %s\n' "$*" >&2; exit "$SKIP"; }
usage() { sed -n '2,30p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }

do_install() {
    local sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        command -v sudo >/dev/null 2>&1 || { echo "vm_run: --install needs root (or sudo)" >&2; exit 1; }
        sudo=sudo
    fi
    set -e
    say "apt-get update"
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -q
    say "apt-get install $APT_PACKAGES"
    # shellcheck disable=SC2086
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $APT_PACKAGES
    say "pip install virtme-ng==$VIRTME_NG_VERSION"
    if ! python3 -m pip install -q --disable-pip-version-check "virtme-ng==$VIRTME_NG_VERSION"; then
        # A distro python3 without a venv refuses (PEP 668): retry past that.
        say "pip refused; retrying with --break-system-packages"
        python3 -m pip install -q --disable-pip-version-check --break-system-packages "virtme-ng==$VIRTME_NG_VERSION"
    fi
    if command -v pyenv >/dev/null 2>&1; then pyenv rehash || true; fi
    set +e
    say "installed; checking:"
    check_vm && say "OK: a VM can be started (kernel $kernel)"
}

# Sets $kernel and $vng, or calls skip().
check_vm() {
    local missing=() k ver
    [ "$(uname -m)" = x86_64 ] || skip "host is $(uname -m), this script boots an x86_64 kernel"
    command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=("qemu-system-x86_64 (apt: qemu-system-x86)")
    vng=$(command -v vng 2>/dev/null) || missing+=("vng (pip: virtme-ng==$VIRTME_NG_VERSION)")
    # virtme-ng needs busybox to build the initramfs for a distro kernel.
    command -v busybox >/dev/null 2>&1 || missing+=("busybox (apt: busybox-static)")
    command -v ip >/dev/null 2>&1 || missing+=("ip (apt: iproute2)")
    command -v modprobe >/dev/null 2>&1 || missing+=("modprobe (apt: kmod)")
    kernel=""
    if [ -n "${VM_KERNEL:-}" ]; then
        if [ -r "$VM_KERNEL" ]; then kernel=$VM_KERNEL
        else missing+=("VM_KERNEL=$VM_KERNEL (not a readable file)"); fi
    else
        for k in $(printf '%s\n' /boot/vmlinuz-* | sort -rV); do
            ver=${k#/boot/vmlinuz-}
            if [ -r "$k" ] && ls /lib/modules/"$ver"/kernel/drivers/net/can/vcan.ko* >/dev/null 2>&1; then
                kernel=$k; break
            fi
        done
        [ -n "$kernel" ] || missing+=("a kernel /boot/vmlinuz-X with /lib/modules/X/.../vcan.ko (apt: linux-image-amd64)")
    fi
    if [ ${#missing[@]} -gt 0 ]; then
        skip "missing: $(printf '%s; ' "${missing[@]}")install with: tools/vm_run.sh --install"
    fi
    return 0
}

rwdirs=()
while [ $# -gt 0 ]; do
    case "$1" in
        --rwdir) [ $# -ge 2 ] || { echo "vm_run: --rwdir needs a directory" >&2; exit 2; }
                 rwdirs+=("$2"); shift 2 ;;
        --rwdir=*) rwdirs+=("${1#--rwdir=}"); shift ;;
        --install) do_install; exit $? ;;
        --check) check_vm; say "OK: a VM can be started (kernel $kernel, vng $vng)"; exit 0 ;;
        -h|--help) usage; exit 0 ;;
        --) shift; break ;;
        -*) echo "vm_run: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) break ;;
    esac
done
[ $# -gt 0 ] || { echo "vm_run: no COMMAND given (usage: tools/vm_run.sh [--rwdir DIR] -- COMMAND...)" >&2; exit 2; }

check_vm
for d in "${rwdirs[@]+"${rwdirs[@]}"}"; do
    [ -d "$d" ] || { echo "vm_run: --rwdir $d: not a directory" >&2; exit 2; }
done

tmp=$(mktemp -d "${TMPDIR:-/tmp}/vm_run.XXXXXX") || { echo "vm_run: mktemp failed" >&2; exit 1; }
vng_pid=""
# shellcheck disable=SC2329 # used by trap
cleanup() {
    [ -n "$vng_pid" ] && kill "$vng_pid" 2>/dev/null
    rm -rf "$tmp"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
mkdir "$tmp/status"

# --- the script the guest runs -------------------------------------------
# The guest starts with a minimal PATH of its own: give it the host's, with
# the directory of the host python3 (sys.executable) first (pyenv shims are bash
# scripts and are very slow over 9p in an emulated guest: ~50 s a call).
guest_path=$PATH
if pybin=$(python3 -c 'import os, sys; print(os.path.dirname(sys.executable))' 2>/dev/null) && [ -n "$pybin" ]; then
    guest_path="$pybin:$guest_path"
fi
{
    echo '#!/bin/bash'
    printf 'status=%q\n' "$tmp/status"
    # shellcheck disable=SC2016 # expanded in the guest
    echo ': > "$status/started"'
    printf 'export PATH=%q\n' "$guest_path"
    echo 'export PYTHONDONTWRITEBYTECODE=1'
    for v in PYTHONPATH VIRTUAL_ENV PYENV_VERSION CI LANG LC_ALL PYTHONHASHSEED PYTEST_ADDOPTS ${VM_PASS_ENV:-}; do
        if [ -n "${!v+set}" ]; then printf 'export %s=%q\n' "$v" "${!v}"; fi
    done
    # shellcheck disable=SC2016 # expanded in the guest
    echo 'finish() { echo "$1" > "$status/rc"; exit "$1"; }'
    printf 'cd %q || finish 1\n' "$repo"
    vcan_out='>&2'; [ "${VM_QUIET:-0}" = 1 ] && vcan_out='>/dev/null'
    for n in ${VM_VCAN-0}; do
        printf 'bash tools/vcan_setup.sh %q %s || { echo "vm_run: tools/vcan_setup.sh %q failed" >&2; finish 1; }\n' "$n" "$vcan_out" "$n"
    done
    printf '%q ' "$@"; echo
    echo 'finish $?'
} > "$tmp/guest.sh"

cpus=${VM_CPUS:-1}
mem=${VM_MEMORY:-2G}
kvm_opt=(--disable-kvm)
# --force-9p: qemu 7.2's old C virtiofsd (/usr/lib/qemu/virtiofsd) answers
# --version, so vng tries it, it fails, and vng falls back to 9p only after
# ~3 s per shared directory. The root is shared read-only either way.
cmd=("$vng" --run "$kernel" "${kvm_opt[@]}" --force-9p
     --cpus "$cpus" --memory "$mem" --user root
     --rwdir="$tmp/status")
for d in "${rwdirs[@]+"${rwdirs[@]}"}"; do
    cmd+=("--rwdir=$(cd "$d" && pwd)")
done
# shellcheck disable=SC2206
cmd+=(${VM_VNG_OPTS:-} --exec "bash $tmp/guest.sh")

say "booting $kernel (${cpus} vCPU, $mem, no KVM) to run: $*"
start=$(date +%s)

# vng hands qemu /proc/self/fd/1 and /proc/self/fd/2 as *file* chardevs. If
# our stdout is a regular file, qemu re-opens (and truncates!) it with
# separate file offsets, so the guest's stdout and stderr and our own lines
# overwrite each other. Route them through FIFOs so qemu only sees pipes.
mkfifo "$tmp/out" "$tmp/err"
cat "$tmp/out" & cat_out=$!
cat "$tmp/err" >&2 & cat_err=$!
timeout --kill-after=15 "${VM_TIMEOUT:-1800}" "${cmd[@]}" </dev/null >"$tmp/out" 2>"$tmp/err" &
vng_pid=$!
wait "$vng_pid"; vng_rc=$?
vng_pid=""
wait "$cat_out" "$cat_err"
took=$(( $(date +%s) - start ))

if [ -f "$tmp/status/rc" ]; then
    rc=$(cat "$tmp/status/rc")
    say "COMMAND exited with status $rc (VM total ${took}s)"
    exit "$rc"
fi
if [ ! -e "$tmp/status/started" ]; then
    [ "$vng_rc" -eq 124 ] && skip "VM did not get to run anything within VM_TIMEOUT=${VM_TIMEOUT:-1800}s"
    skip "vng exited with status $vng_rc before the guest ran anything (command: ${cmd[*]})"
fi
if [ "$vng_rc" -eq 124 ] || [ "$vng_rc" -eq 137 ]; then
    echo "vm_run: COMMAND did not finish within VM_TIMEOUT=${VM_TIMEOUT:-1800}s; VM killed" >&2
    exit 124
fi
echo "vm_run: the VM stopped before COMMAND finished (vng status $vng_rc, ${took}s)" >&2
[ "$vng_rc" -ne 0 ] && exit "$vng_rc"
exit 1
