#!/bin/bash
# Runs inside the tools/vcan-vm guest, as root, started by virtme-ng's --exec.
#
#   guest.sh RUN_DIR
#
# RUN_DIR is a host folder shared read-write with the guest (--rwdir). The host reads
# the files left there; it does not see this script's own output unless it asks
# vng for --verbose. Files, in the order they appear:
#   booted      the guest reached user space
#   vcan.log    output of modprobe / ip link
#   vcan.failed vcan0 could not be brought up (see vcan.log); nothing else runs
#   vcan.up     vcan0 is up
#   stdout, stderr   the job's own output, written as it runs (9p is mounted sync)
#   rc          the job's exit code, written last (renamed into place)
# job.sh, written by the host, sets job_cwd, the array job_cmd and exports the
# caller's environment.
set -u
run=$1

: > "$run/booted"

# modprobe finds the unpacked Debian kernel's modules because virtme-ng links
# /lib/modules/$(uname -r) to <kernel>/lib/modules/<version> (modules.dep made by
# depmod at setup time). modprobe resolves the dependencies (vcan needs can-dev,
# can-raw needs can); can-raw is loaded here rather than left to the kernel's
# on-demand loading when the first AF_CAN socket opens.
if ! {
    modprobe vcan &&
        modprobe can-raw &&
        { ip link show dev vcan0 > /dev/null 2>&1 || ip link add dev vcan0 type vcan; } &&
        ip link set up dev vcan0 &&
        ip -details link show dev vcan0
} > "$run/vcan.log" 2>&1; then
    : > "$run/vcan.failed"
    exit 0
fi
: > "$run/vcan.up"

job_cwd=/
job_cmd=(false)
# shellcheck source=/dev/null
source "$run/job.sh"  # sets job_cwd, job_cmd
if cd "$job_cwd"; then
    "${job_cmd[@]}" < /dev/null > "$run/stdout" 2> "$run/stderr"
    rc=$?
else
    echo "vcan-vm guest: cannot cd to $job_cwd" > "$run/stderr"
    rc=126
fi
echo "$rc" > "$run/rc.tmp" && mv "$run/rc.tmp" "$run/rc"
