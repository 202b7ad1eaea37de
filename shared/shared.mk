# shared.mk - builds the shared free-floating dynamics (shared/*.c) as a static library, natively and for ARM.
SHARED_SRC  := $(wildcard shared/*.c)
SHARED_HDR  := $(wildcard shared/*.h)
NATIVE_LIBFFD := $(NATIVE)/libffd.a
ARM_LIBFFD    := $(ARM)/libffd.a

$(NATIVE)/shared/%.o: shared/%.c $(SHARED_HDR)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -c $< -o $@

$(ARM)/shared/%.o: shared/%.c $(SHARED_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared -c $< -o $@

$(NATIVE_LIBFFD): $(patsubst shared/%.c,$(NATIVE)/shared/%.o,$(SHARED_SRC))
	rm -f $@ && ar rcs $@ $^

$(ARM_LIBFFD): $(patsubst shared/%.c,$(ARM)/shared/%.o,$(SHARED_SRC))
	rm -f $@ && $(CROSS_COMPILE)ar rcs $@ $^
