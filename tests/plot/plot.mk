# plot.mk - fw_fly: the firmware's control core flying a trajectory image against the HIL plant, writing real telemetry logs for the plot tests.
FW_FLY := $(NATIVE)/tests/plot/fw_fly

$(FW_FLY): tests/plot/fw_fly.c $(FW_NATIVE_LIB) $(NATIVE_LIBPLANT) $(NATIVE_LIBFFD)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) $(FW_TEST_CFLAGS) $< $(FW_NATIVE_LIB) $(NATIVE_LIBPLANT) $(NATIVE_LIBFFD) $(LDLIBS) -o $@

# pytest's plot tests fly with it (tests/plot/conftest.py builds it through make as well).
test-py: $(FW_FLY)
