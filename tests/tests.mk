# tests.mk - C unit tests of shared/: each tests/shared/test_NAME.c is one program, built natively and for ARM.
SHARED_TESTS := $(patsubst tests/shared/%.c,%,$(wildcard tests/shared/test_*.c))
C_TESTS += $(SHARED_TESTS)

$(NATIVE)/tests/test_%: tests/shared/test_%.c tests/ctest.h tests/shared/testutil.h $(NATIVE_LIBFFD)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -Itests $< $(NATIVE_LIBFFD) $(LDLIBS) -o $@

$(ARM)/tests/test_%: tests/shared/test_%.c tests/ctest.h tests/shared/testutil.h $(ARM_LIBFFD)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared -Itests $< $(ARM_LIBFFD) $(ARM_LDFLAGS) $(LDLIBS) -o $@
