#!/bin/sh
# init.sh - /init of the run-on-vcan guest: loads CAN+9p modules, brings up lo and vcan, runs the job chrooted into the host, powers off.
#
# Runs under busybox from the initramfs. The job comes from the writable 9p
# share "job" (a directory the launcher created on the host):
#   guest.env  shell variables: ROV_IFACE, ROV_MSIZE, ROV_HOST_CACHE
#   rw.list    one "TAG ABSOLUTE-PATH" line per writable share, mounted over that path in the chroot
#   cmd.sh     the job itself (environment, cd, exec), run by the host's /bin/sh inside the chroot
# and the guest writes back stdout, stderr and rc (the exit status) there.
/bin/busybox mkdir -p /usr/bin /usr/sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

say() { echo "run-on-vcan-guest: $*"; }
die() {
    say "FATAL: $*"
    [ -d /job/. ] && echo 125 > /job/rc.tmp && mv /job/rc.tmp /job/rc
    sync
    reboot -f
    sleep 5
}

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
mkdir -p /dev/pts /dev/shm
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts /dev/pts
mount -t tmpfs -o mode=1777 tmpfs /dev/shm

for m in $(cat /etc/modules.load); do
    insmod "/lib/modules/$m" || die "insmod $m failed"
done

mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144 job /job || die "cannot mount the job share"
ROV_IFACE=vcan0
ROV_MSIZE=262144
ROV_HOST_CACHE=loose
. /job/guest.env

mount -t 9p -o "trans=virtio,version=9p2000.L,ro,msize=$ROV_MSIZE,cache=$ROV_HOST_CACHE" host /host \
    || die "cannot mount the host root share"

ip link set lo up || die "cannot bring up lo"
# Socket receive buffers: the bus recorder (candump -r, hil/canlog.py) and the plant's CAN socket ask
# for megabytes (a lockstep flight runs as fast as the machine allows); the kernel's default caps
# SO_RCVBUF at 208 KiB.
echo 16777216 > /proc/sys/net/core/rmem_max || die "cannot raise net.core.rmem_max"
echo 1048576 > /proc/sys/net/core/rmem_default || die "cannot raise net.core.rmem_default"
# busybox ip knows "type vcan" (it only passes the kind on); the host's iproute2 is the fallback.
if ! ip link add dev "$ROV_IFACE" type vcan 2>/dev/null; then
    chroot /host /sbin/ip link add dev "$ROV_IFACE" type vcan || die "cannot create $ROV_IFACE"
fi
ip link set up "$ROV_IFACE" || die "cannot bring up $ROV_IFACE"

mount -t proc proc /host/proc
mount -t sysfs sysfs /host/sys
mount -o bind /dev /host/dev
mount -o bind /dev/pts /host/dev/pts
mount -o bind /dev/shm /host/dev/shm
mount -t tmpfs -o mode=1777 tmpfs /host/tmp
[ -d /host/run ] && mount -t tmpfs -o mode=755 tmpfs /host/run
[ -d /host/var/tmp ] && mount -t tmpfs -o mode=1777 tmpfs /host/var/tmp
# The writable shares last: one may lie under /tmp (a pytest tmp_path, say), then its mount
# point is created in the tmpfs just mounted there.
while read -r tag path; do
    [ -n "$tag" ] || continue
    [ -d "/host$path" ] || mkdir -p "/host$path" 2>/dev/null
    mount -t 9p -o "trans=virtio,version=9p2000.L,msize=$ROV_MSIZE" "$tag" "/host$path" \
        || die "cannot mount writable share $tag on $path"
done < /job/rw.list

say "booted in $(cut -d' ' -f1 /proc/uptime) s (kernel $(uname -r), $ROV_IFACE up)"
echo booted > /job/booted
chroot /host /bin/sh -c "$(cat /job/cmd.sh)" run-on-vcan </dev/null >>/job/stdout 2>>/job/stderr
rc=$?
echo "$rc" > /job/rc.tmp && mv /job/rc.tmp /job/rc
sync
say "job exited with $rc after $(cut -d' ' -f1 /proc/uptime) s uptime"
reboot -f
sleep 5
