# campaign.mk - the Monte Carlo campaign (campaign/): the plant's truth tests, the native driver, `make campaign`, its bench and CI check.
# (campaign/ sorts before hil/: the plant library is named by its path, its variables are not set yet.)
C_TESTS += test_mismatch

$(NATIVE)/tests/test_mismatch: tests/campaign/test_mismatch.c tests/ctest.h $(NATIVE)/hil/plant/libhilplant.a $(NATIVE_LIBFFD)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -Ihil/plant -Itests $< $(NATIVE)/hil/plant/libhilplant.a $(NATIVE_LIBFFD) $(LDLIBS) -o $@

$(ARM)/tests/test_mismatch: tests/campaign/test_mismatch.c tests/ctest.h $(ARM)/hil/plant/libhilplant.a $(ARM_LIBFFD)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared -Ihil/plant -Itests $< $(ARM)/hil/plant/libhilplant.a $(ARM_LIBFFD) $(ARM_LDFLAGS) $(LDLIBS) -o $@
