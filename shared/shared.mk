# shared.mk - builds the shared free-floating dynamics (shared/*.c) as a static library, natively and for ARM.
NATIVE_LIBFFD := $(NATIVE)/libffd.a
ARM_LIBFFD    := $(ARM)/libffd.a
$(eval $(call c_lib,shared,shared,libffd.a,$(wildcard shared/*.c),-Ishared))
