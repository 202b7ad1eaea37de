# vm.mk - run-on-vcan (hil/vm): the smoke program natively and for ARM, the guest initramfs, and `make hil-vm-smoke`.
HIL_VM_OUT := $(BUILD)/hil/vm
RUN_ON_VCAN := hil/vm/run-on-vcan

.PHONY: hil-vm-initramfs hil-vm-smoke

$(eval $(call c_prog,hil/vm/cansmoke,hil/vm/cansmoke.c,,))

# The builder caches by itself (rebuilds when init.sh, the modules, busybox or the kernel change).
hil-vm-initramfs:
	python3 hil/vm/initramfs.py --out $(HIL_VM_OUT)

# One guest boot (or the direct path on a host with vcan): C frame under qemu-arm, python-can frame, timings.
hil-vm-smoke: $(NATIVE)/hil/vm/cansmoke $(ARM)/hil/vm/cansmoke hil-vm-initramfs
	$(PY) -m pytest -m hil -p no:cacheprovider tests/hil/test_vcan_guest.py -s

# make test: the vcan smoke test (it proves the bus the rig stands on) among the guest-bound checks.
TEST_GUEST += hil-vm-smoke
