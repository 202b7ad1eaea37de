# armvm.mk - optional `make hil-armvm`: the ARM firmware on Debian's armhf kernel under qemu-system-arm (-M virt) with vcan, beside a C bus partner; not part of `make test`.
HIL_ARMVM_OUT := $(BUILD)/hil/armvm
ARMVM_DRIVES_NATIVE := $(NATIVE)/hil/armvm/armvm-drives
ARMVM_DRIVES_ARM := $(ARM)/hil/armvm/armvm-drives
ARMVM_CFLAGS := -Ishared -Ifirmware -Ihil/plant -Itests

.PHONY: hil-armvm hil-armvm-compare

$(eval $(call c_prog,hil/armvm/armvm-drives,hil/armvm/drives.c,$(ARMVM_CFLAGS),\
  firmware/libfw.a hil/plant/libhilplant.a libffd.a))

# One boot of the ARM guest: cansmoke, the RK4 bench, the firmware against the drives (docs/hil.md, "ARM kernel guest").
# Needs `bash tools/setup.sh --armvm` once (qemu-system-arm, the armhf kernel and busybox); says so if not.
hil-armvm: $(FW_ARM_BIN) $(ARMVM_DRIVES_ARM) $(ARM)/hil/vm/cansmoke
	python3 hil/armvm/run.py arm --out $(HIL_ARMVM_OUT)

# The same workload on today's path: the x86 run-on-vcan guest, the firmware under qemu-arm.
hil-armvm-compare: $(FW_ARM_BIN) $(ARMVM_DRIVES_NATIVE) $(ARM)/hil/vm/cansmoke hil-vm-initramfs
	python3 hil/armvm/run.py x86 --out $(HIL_ARMVM_OUT)
