# Makefile - builds the shared C math, the host binding, the firmware (native and ARM) and runs tests/benchmarks.
#
# Components add themselves through their own fragment (shared/shared.mk,
# host/host.mk, firmware/firmware.mk, hil/hil.mk). Each fragment appends its
# C test programs to C_TESTS (built natively as build/native/tests/NAME and for
# ARM as build/arm/tests/NAME, run under qemu-arm) and its benchmark targets
# to BENCHES.

BUILD        ?= build
NATIVE       := $(BUILD)/native
ARM          := $(BUILD)/arm
CC           ?= cc
CROSS_COMPILE ?= arm-linux-gnueabihf-
ARM_CC       := $(CROSS_COMPILE)gcc
QEMU_ARM     ?= qemu-arm-static
VENV         ?= .venv
PY           := $(VENV)/bin/python

WARN         := -std=c11 -Wall -Wextra -Werror -Wshadow -Wdouble-promotion -Wstrict-prototypes
# Every compile writes the headers it read beside its output (x.o -> x.d, a test program -> NAME.d);
# the end of this file reads them back, so editing a header rebuilds what includes it.
DEPFLAGS     := -MMD -MP
# 64-bit off_t on 32-bit ARM too (telemetry logs and trajectories are sized with stat()).
CFLAGS_BASE  := $(WARN) $(DEPFLAGS) -O2 -g -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE -D_FILE_OFFSET_BITS=64
NATIVE_CFLAGS := $(CFLAGS_BASE) -fPIC
# ATSAMA5D36: Cortex-A5 with NEON/VFPv4, hard float ABI. Static, so the same
# binary runs on the board, under qemu-arm on a PC and inside the HIL guest.
ARM_CFLAGS   := $(CFLAGS_BASE) -mcpu=cortex-a5 -mfpu=neon-vfpv4 -mfloat-abi=hard
ARM_LDFLAGS  := -static
LDLIBS       := -lm

C_TESTS      :=
BENCHES      :=
TEST_GUEST   :=

# $(eval $(call c_objs,TREE,COMPILE,SRCDIR,OBJDIR)): TREE/OBJDIR/NAME.o from SRCDIR/NAME.c with COMPILE
# (the compiler and its flags).
define c_objs
$(1)/$(4)/%.o: $(3)/%.c
	@mkdir -p $$(@D)
	$(2) -c $$< -o $$@
endef

# $(eval $(call c_lib,SRCDIR,OBJDIR,LIB,SOURCES,FLAGS)): SOURCES (files of SRCDIR) compiled with FLAGS
# into the archive LIB, named inside each build tree ($(NATIVE)/LIB and $(ARM)/LIB, objects in OBJDIR);
# every other file of SRCDIR compiles the same way into OBJDIR.
define c_lib
$(call c_objs,$$(NATIVE),$$(CC) $$(NATIVE_CFLAGS) $(5),$(1),$(2))
$(call c_objs,$$(ARM),$$(ARM_CC) $$(ARM_CFLAGS) $(5),$(1),$(2))
$$(NATIVE)/$(3): $$(patsubst $(1)/%.c,$$(NATIVE)/$(2)/%.o,$(4))
	rm -f $$@ && ar rcs $$@ $$^
$$(ARM)/$(3): $$(patsubst $(1)/%.c,$$(ARM)/$(2)/%.o,$(4))
	rm -f $$@ && $$(CROSS_COMPILE)ar rcs $$@ $$^
endef

# $(eval $(call c_prog,PATH,SOURCE,FLAGS,LIBS)): the program $(NATIVE)/PATH and $(ARM)/PATH from its one .c file
# SOURCE with FLAGS, linked with LIBS named inside each build tree (e.g. libffd.a for $(NATIVE)/libffd.a and
# $(ARM)/libffd.a).
define c_prog
$(if $(word 2,$(2)),$(error $(1): one source file, not "$(2)"))
$$(NATIVE)/$(1): $(2) $$(addprefix $$(NATIVE)/,$(4))
	@mkdir -p $$(@D)
	$$(CC) $$(NATIVE_CFLAGS) $(3) $(2) $$(addprefix $$(NATIVE)/,$(4)) $$(LDLIBS) -o $$@
$$(ARM)/$(1): $(2) $$(addprefix $$(ARM)/,$(4))
	@mkdir -p $$(@D)
	$$(ARM_CC) $$(ARM_CFLAGS) $(3) $(2) $$(addprefix $$(ARM)/,$(4)) $$(ARM_LDFLAGS) $$(LDLIBS) -o $$@
endef

# $(eval $(call c_test,NAME,SOURCE,FLAGS,LIBS)): the C unit test NAME (the program tests/NAME), appended to C_TESTS.
define c_test
C_TESTS += $(1)
$(call c_prog,tests/$(1),$(2),$(3),$(4))
endef

.PHONY: all host firmware test test-checks test-busy hil-busy test-c test-c-native test-c-arm test-py lint format bench hil demo clean

all: host firmware

include shared/shared.mk
include tests/tests.mk
# Every other component's fragment (host/host.mk, firmware/firmware.mk, hil/hil.mk, shared/link/link.mk, ...).
include $(filter-out shared/shared.mk tests/tests.mk,$(sort $(wildcard */*.mk */*/*.mk)))

# Two phases. First every check but the HIL rig, TEST_JOBS at a time (make -j, each target's output
# in one piece): the guest-bound ones (TEST_GUEST, e.g. the vcan checks in a TCG guest) start first,
# pytest next (much of its time is waiting), then C natively and for ARM under qemu-arm, lint and types,
# the components' extra checks (TEST_EXTRA, e.g. a bounded fuzz run). Then the HIL rig (HIL_TEST)
# alone: its real-time flight is judged on a machine doing nothing else.
TEST_JOBS ?= 3
test:
	$(MAKE) --no-print-directory -j$(TEST_JOBS) --output-sync=target test-checks
	$(MAKE) --no-print-directory $(HIL_TEST)

test-checks: $(TEST_GUEST) test-py test-c lint $(TEST_EXTRA)

# The same with two CPU-hog processes running throughout (hil/hogs.py starts and kills them; at most 1 h).
test-busy:
	$(PY) -m hil.hogs 2 --timeout 3600 -- $(MAKE) test

test-c: test-c-native test-c-arm

test-c-native: $(addprefix $(NATIVE)/tests/,$(C_TESTS))
	@set -e; for t in $^; do echo "== native $$t"; $$t; done

test-c-arm: $(addprefix $(ARM)/tests/,$(C_TESTS))
	@set -e; for t in $^; do echo "== qemu-arm $$t"; $(QEMU_ARM) $$t; done

# Every C file of the repository, in the one style of .clang-format (`make format` applies it).
C_SOURCES := $(shell git ls-files '*.c' '*.h' 2>/dev/null)

lint: host
	$(VENV)/bin/ruff check host hil campaign tests
	$(VENV)/bin/ruff format --check host hil campaign tests
	$(VENV)/bin/mypy
	$(VENV)/bin/clang-format --dry-run -Werror $(C_SOURCES)

format:
	$(VENV)/bin/clang-format -i $(C_SOURCES)
	$(VENV)/bin/ruff format host hil campaign tests

# pytest runs beside other targets (make test): everything its tests build is built before it starts.
# PYTEST_JOBS worker processes (pytest-xdist) take the tests as they free up: most of the tests' time is
# spent waiting on a pty, a bus or a child process, not on a CPU.
PYTEST_JOBS ?= 3
test-py: host link-harness
	$(VENV)/bin/pytest -n $(PYTEST_JOBS) --dist worksteal

bench: $(BENCHES)

clean:
	rm -rf $(BUILD) host/_shared*.so

# The header dependencies of the last builds (DEPFLAGS).
-include $(shell find $(NATIVE) $(ARM) $(FUZZ_DIR) -name 'corpus-*' -prune -o -name '*.d' -type f -print 2>/dev/null)
