# plot.mk - fw_fly: the firmware's control core flying a trajectory image against the HIL plant, writing real telemetry logs for the plot tests.
FW_FLY := $(NATIVE)/tests/plot/fw_fly

$(eval $(call c_prog,tests/plot/fw_fly,tests/plot/fw_fly.c,$(FW_TEST_CFLAGS),firmware/libfw.a hil/plant/libhilplant.a libffd.a))

# pytest's plot tests fly with it (tests/plot/conftest.py builds it through make as well).
test-py: $(FW_FLY)
