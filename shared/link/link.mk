# link.mk - the serial link: protocol library, firmware-side test harness, C tests, fuzzers and the upload bench.
LINK_SRC     := $(wildcard shared/link/*.c)
LINK_HDR     := shared/link/link.h
# The firmware's own objects for the link server, its store and the serial seam (firmware/firmware.mk builds them,
# with the firmware's flags); mailbox, traj and faults come from its libfw.a.
LINK_FW_HDR  := $(wildcard firmware/*.h) $(LINK_HDR)
LINK_TESTS   := $(patsubst tests/link/%.c,%,$(wildcard tests/link/test_link_*.c))
C_TESTS      += $(LINK_TESTS)
BENCHES      += bench-upload
TEST_EXTRA   += fuzz-link-ci

NATIVE_LIBLINK := $(NATIVE)/liblink.a
ARM_LIBLINK    := $(ARM)/liblink.a
LINK_HARNESS_NATIVE := $(NATIVE)/link/fw_harness
LINK_HARNESS_ARM    := $(ARM)/link/fw_harness

$(NATIVE)/link/%.o: shared/link/%.c $(LINK_HDR)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared/link -c $< -o $@

$(ARM)/link/%.o: shared/link/%.c $(LINK_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared/link -c $< -o $@

$(NATIVE_LIBLINK): $(patsubst shared/link/%.c,$(NATIVE)/link/%.o,$(LINK_SRC))
	rm -f $@ && ar rcs $@ $^

$(ARM_LIBLINK): $(patsubst shared/link/%.c,$(ARM)/link/%.o,$(LINK_SRC))
	rm -f $@ && $(CROSS_COMPILE)ar rcs $@ $^

LINK_FW_NATIVE_OBJ := $(NATIVE)/firmware/link_server.o $(NATIVE)/firmware/store.o $(NATIVE)/firmware/seam_linux.o $(FW_NATIVE_LIB)
LINK_FW_ARM_OBJ    := $(ARM)/firmware/link_server.o $(ARM)/firmware/store.o $(ARM)/firmware/seam_linux.o $(FW_ARM_LIB)

$(LINK_HARNESS_NATIVE): tests/link/fw_harness.c $(LINK_FW_NATIVE_OBJ) $(NATIVE_LIBLINK) $(NATIVE_LIBFFD) $(LINK_FW_HDR)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -pthread -Ishared $< $(LINK_FW_NATIVE_OBJ) $(NATIVE_LIBLINK) $(NATIVE_LIBFFD) $(LDLIBS) -o $@

$(LINK_HARNESS_ARM): tests/link/fw_harness.c $(LINK_FW_ARM_OBJ) $(ARM_LIBLINK) $(ARM_LIBFFD) $(LINK_FW_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -pthread -Ishared $< $(LINK_FW_ARM_OBJ) $(ARM_LIBLINK) $(ARM_LIBFFD) $(ARM_LDFLAGS) $(LDLIBS) -o $@

link-harness: $(LINK_HARNESS_NATIVE) $(LINK_HARNESS_ARM)

# C unit tests: tests/link/test_link_NAME.c, linked with the protocol and the firmware's store/traj.
$(NATIVE)/tests/test_link_%: tests/link/test_link_%.c tests/ctest.h $(NATIVE_LIBLINK) $(LINK_FW_NATIVE_OBJ)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -pthread -Ishared -Itests $< $(LINK_FW_NATIVE_OBJ) $(NATIVE_LIBLINK) $(NATIVE_LIBFFD) $(LDLIBS) -o $@

$(ARM)/tests/test_link_%: tests/link/test_link_%.c tests/ctest.h $(ARM_LIBLINK) $(LINK_FW_ARM_OBJ)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -pthread -Ishared -Itests $< $(LINK_FW_ARM_OBJ) $(ARM_LIBLINK) $(ARM_LIBFFD) $(ARM_LDFLAGS) $(LDLIBS) -o $@

# Fuzzers: libFuzzer + ASan + UBSan on the frame decoder, the message parser and the sequencing.
FUZZ_CC      ?= clang
FUZZ_DIR     := $(BUILD)/fuzz
FUZZ_CFLAGS  := -std=c11 -g -O1 -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE \
                -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -Ishared/link
FUZZERS      := $(patsubst tests/link/fuzz_%.c,%,$(wildcard tests/link/fuzz_*.c))
FUZZ_SECONDS ?= 300
FUZZ_CI_SECONDS ?= 8

$(FUZZ_DIR)/fuzz_%: tests/link/fuzz_%.c $(LINK_SRC) $(LINK_HDR)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $< $(LINK_SRC) -o $@

# Long run (documented in docs/link.md): make fuzz FUZZ_SECONDS=3600
fuzz: $(addprefix $(FUZZ_DIR)/fuzz_,$(FUZZERS))
	@set -e; for f in $(FUZZERS); do mkdir -p $(FUZZ_DIR)/corpus-$$f; \
	  echo "== fuzz_$$f $(FUZZ_SECONDS) s"; \
	  $(FUZZ_DIR)/fuzz_$$f -max_total_time=$(FUZZ_SECONDS) -max_len=2200 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/crash-$$f- $(FUZZ_DIR)/corpus-$$f; done

# Bounded run for CI (make test): a few seconds per fuzzer.
fuzz-link-ci: $(addprefix $(FUZZ_DIR)/fuzz_,$(FUZZERS))
	@set -e; for f in $(FUZZERS); do mkdir -p $(FUZZ_DIR)/corpus-$$f; \
	  echo "== fuzz_$$f $(FUZZ_CI_SECONDS) s (CI)"; \
	  $(FUZZ_DIR)/fuzz_$$f -max_total_time=$(FUZZ_CI_SECONDS) -max_len=2200 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/crash-$$f- $(FUZZ_DIR)/corpus-$$f >$(FUZZ_DIR)/ci-$$f.log 2>&1 \
	    || { tail -n 40 $(FUZZ_DIR)/ci-$$f.log; exit 1; }; tail -n 3 $(FUZZ_DIR)/ci-$$f.log; done

bench-upload: host $(LINK_HARNESS_NATIVE) $(LINK_HARNESS_ARM)
	$(PY) tests/link/bench_upload.py --harness $(LINK_HARNESS_NATIVE) --arm $(LINK_HARNESS_ARM)

.PHONY: link-harness fuzz fuzz-link-ci bench-upload
