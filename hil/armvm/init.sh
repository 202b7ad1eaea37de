#!/bin/sh
# init.sh - /init of the ARM guest (hil/armvm): loads the CAN modules, brings up lo and vcan0, runs /armvm/job.sh, powers off.
#
# Everything the job needs is in the initramfs (static ARM programs, their configuration); the
# results go to the console (ttyAMA0), one "ARMVM-..." marker line per fact the launcher reads.
/bin/busybox mkdir -p /usr/bin /usr/sbin /proc /sys /dev /tmp
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

die() {
    echo "ARMVM-FATAL: $*"
    poweroff -f
    sleep 5
}

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev 2>/dev/null
for m in $(cat /etc/modules.load); do
    insmod "/lib/modules/$m" || die "insmod $m failed"
done
ip link set lo up || die "cannot bring up lo"
ip link add dev vcan0 type vcan || die "cannot create vcan0"
ip link set up vcan0 || die "cannot bring up vcan0"
echo "ARMVM-BOOTED: $(cut -d' ' -f1 /proc/uptime) $(uname -r) $(uname -m)"
cd /armvm && sh ./job.sh
echo "ARMVM-RC: $?"
echo "ARMVM-UPTIME: $(cut -d' ' -f1 /proc/uptime)"
poweroff -f
sleep 5
