# campaign.mk - the Monte Carlo campaign (campaign/): the plant's truth tests, the native driver, `make campaign`, its bench and CI check.
# (campaign/ sorts before hil/: the plant library is named by its path, its variables are not set yet.)
C_TESTS += test_mismatch

$(NATIVE)/tests/test_mismatch: tests/campaign/test_mismatch.c tests/ctest.h $(NATIVE)/hil/plant/libhilplant.a $(NATIVE_LIBFFD)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -Ihil/plant -Itests $< $(NATIVE)/hil/plant/libhilplant.a $(NATIVE_LIBFFD) $(LDLIBS) -o $@

$(ARM)/tests/test_mismatch: tests/campaign/test_mismatch.c tests/ctest.h $(ARM)/hil/plant/libhilplant.a $(ARM_LIBFFD)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared -Ihil/plant -Itests $< $(ARM)/hil/plant/libhilplant.a $(ARM_LIBFFD) $(ARM_LDFLAGS) $(LDLIBS) -o $@

# The native driver: the firmware's own core (libfw.a, unchanged) against the plant and its drives.
CAMPAIGN_BIN := $(NATIVE)/campaign/campaign-run
CAMPAIGN_SRC := campaign/run.c campaign/main.c
CAMPAIGN_LIBS := $(NATIVE)/firmware/libfw.a $(NATIVE)/hil/plant/libhilplant.a $(NATIVE)/libffd.a

$(NATIVE)/campaign/%.o: campaign/%.c campaign/campaign.h $(wildcard firmware/*.h) $(wildcard hil/plant/*.h) shared/ffd.h
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -Ifirmware -Ihil/plant -Icampaign -c $< -o $@

$(CAMPAIGN_BIN): $(patsubst campaign/%.c,$(NATIVE)/campaign/%.o,$(CAMPAIGN_SRC)) $(CAMPAIGN_LIBS)
	$(CC) $(filter %.o,$^) $(CAMPAIGN_LIBS) $(LDLIBS) -pthread -o $@
