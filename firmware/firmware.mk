# firmware.mk - the ovf-fw daemon (ARM cross build and native build), its C unit tests and the control-cycle benchmark.
FW_CORE_SRC := firmware/faults.c firmware/traj.c firmware/mailbox.c firmware/keys.c firmware/config.c firmware/canopen.c firmware/vision.c \
               firmware/nmt_master.c firmware/hb_consumer.c firmware/emcy_consumer.c firmware/cia402_master.c \
               firmware/sdo_client.c firmware/dcf.c firmware/boot.c \
               firmware/control.c firmware/core.c firmware/telemetry.c firmware/trajmeta.c firmware/seam_linux.c
FW_CFLAGS   := -pthread -Ishared -Ifirmware
FW_DAEMON_SRC := firmware/main.c firmware/link_server.c firmware/store.c

FW_NATIVE_LIB := $(NATIVE)/firmware/libfw.a
FW_ARM_LIB    := $(ARM)/firmware/libfw.a
FW_NATIVE_BIN := $(NATIVE)/firmware/ovf-fw
FW_ARM_BIN    := $(ARM)/firmware/ovf-fw

BENCHES     += bench-fw

# libfw.a: the core; the daemon's own objects (FW_DAEMON_SRC) compile by the same rule.
$(eval $(call c_lib,firmware,firmware,firmware/libfw.a,$(FW_CORE_SRC),$(FW_CFLAGS)))

$(FW_NATIVE_BIN): $(patsubst firmware/%.c,$(NATIVE)/firmware/%.o,$(FW_DAEMON_SRC)) $(FW_NATIVE_LIB) $(NATIVE_LIBFFD) $(NATIVE)/liblink.a
	$(CC) -pthread $(filter %.o,$^) $(FW_NATIVE_LIB) $(NATIVE_LIBFFD) $(NATIVE)/liblink.a $(LDLIBS) -o $@

$(FW_ARM_BIN): $(patsubst firmware/%.c,$(ARM)/firmware/%.o,$(FW_DAEMON_SRC)) $(FW_ARM_LIB) $(ARM_LIBFFD) $(ARM)/liblink.a
	$(ARM_CC) -pthread $(ARM_LDFLAGS) $(filter %.o,$^) $(FW_ARM_LIB) $(ARM_LIBFFD) $(ARM)/liblink.a $(LDLIBS) -o $@

# C unit tests: tests/firmware/test_fw_NAME.c, natively and for ARM (run under qemu-arm by test-c-arm).
# The bus-less rig (fw_sim.h) flies against the HIL plant's drives and physics (hil/plant's library).
FW_TEST_CFLAGS := $(FW_CFLAGS) -Ihil/plant -Itests -Itests/firmware
FW_TESTS    := $(patsubst tests/firmware/%.c,%,$(wildcard tests/firmware/test_fw_*.c))
$(foreach t,$(FW_TESTS),$(eval $(call c_test,$(t),tests/firmware/$(t).c,$(FW_TEST_CFLAGS),\
  firmware/libfw.a hil/plant/libhilplant.a libffd.a)))

firmware: $(FW_ARM_BIN) $(FW_NATIVE_BIN) $(ARM_LIBFFD) $(addprefix $(ARM)/tests/,$(FW_TESTS))

# Cost of one control cycle (fw_core_step while RUNNING, no I/O): native time, callgrind and qemu instruction counts.
FW_BENCH_NATIVE := $(NATIVE)/firmware/bench_fw
FW_BENCH_ARM    := $(ARM)/firmware/bench_fw

$(eval $(call c_prog,firmware/bench_fw,tests/firmware/bench_fw.c,$(FW_TEST_CFLAGS),\
  firmware/libfw.a hil/plant/libhilplant.a libffd.a))

bench-fw: $(FW_BENCH_NATIVE) $(FW_BENCH_ARM)
	$(PY) tests/firmware/bench_fw.py --native $(FW_BENCH_NATIVE) --arm $(FW_BENCH_ARM) --qemu $(QEMU_ARM)

.PHONY: firmware bench-fw
