# link.mk - the serial link: protocol library, firmware-side test harness, C tests, fuzzers and the upload bench.
LINK_SRC     := $(wildcard shared/link/*.c)
# The firmware's own objects for the link server, its store and the serial seam (firmware/firmware.mk builds them,
# with the firmware's flags); mailbox, traj and faults come from its libfw.a. Named inside each build tree.
LINK_FW_OBJ  := firmware/link_server.o firmware/store.o firmware/seam_linux.o firmware/libfw.a
BENCHES      += bench-upload
TEST_EXTRA   += fuzz-link-ci

LINK_HARNESS_NATIVE := $(NATIVE)/link/fw_harness
LINK_HARNESS_ARM    := $(ARM)/link/fw_harness
$(eval $(call c_lib,shared/link,link,liblink.a,$(LINK_SRC),-Ishared/link))

$(eval $(call c_prog,link/fw_harness,tests/link/fw_harness.c,-pthread -Ishared,$(LINK_FW_OBJ) liblink.a libffd.a))

link-harness: $(LINK_HARNESS_NATIVE) $(LINK_HARNESS_ARM)

# C unit tests: tests/link/test_link_NAME.c, linked with the protocol and the firmware's store/traj.
$(foreach t,$(patsubst tests/link/%.c,%,$(wildcard tests/link/test_link_*.c)),\
  $(eval $(call c_test,$(t),tests/link/$(t).c,-pthread -Ishared -Itests,$(LINK_FW_OBJ) liblink.a libffd.a)))

# Fuzzers: libFuzzer + ASan + UBSan on the frame decoder, the message parser and the sequencing. Their objects
# (those of tests/fuzz/fuzz.mk too) are compiled from any source of the tree into FUZZ_DIR/obj.
FUZZ_CC      ?= clang
FUZZ_DIR     := $(BUILD)/fuzz
FUZZ_CFLAGS  := -std=c11 $(DEPFLAGS) -g -O1 -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE \
                -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -Ishared -Ishared/link -Ifirmware
FUZZERS      := $(patsubst tests/link/fuzz_%.c,%,$(wildcard tests/link/fuzz_*.c))
FUZZ_SECONDS ?= 300
FUZZ_CI_SECONDS ?= 8

.PRECIOUS: $(FUZZ_DIR)/obj/%.o
$(FUZZ_DIR)/obj/%.o: %.c
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@

$(FUZZ_DIR)/fuzz_%: $(FUZZ_DIR)/obj/tests/link/fuzz_%.o $(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(LINK_SRC))
	$(FUZZ_CC) $(FUZZ_CFLAGS) $^ -o $@

# $(call fuzz_each,PREFIX,NAMES,MAX_LEN,SECONDS[,ci]): the recipe that runs every fuzzer FUZZ_DIR/PREFIXNAME of
# NAMES for SECONDS on its corpus; with ci its output goes to a log, of which only the tail is shown.
define fuzz_each
@set -e; for f in $(2); do mkdir -p $(FUZZ_DIR)/corpus-$(1)$$f; echo "== $(1)$$f $(4) s$(if $(5), (CI))"; \
  $(FUZZ_DIR)/$(1)$$f -max_total_time=$(4) -max_len=$(3) -print_final_stats=1 -artifact_prefix=$(FUZZ_DIR)/crash-$(1)$$f- \
    $(FUZZ_DIR)/corpus-$(1)$$f $(if $(5),>$(FUZZ_DIR)/ci-$(1)$$f.log 2>&1 \
    || { tail -n 40 $(FUZZ_DIR)/ci-$(1)$$f.log; exit 1; }; tail -n 3 $(FUZZ_DIR)/ci-$(1)$$f.log); done
endef

# Long run (documented in docs/link.md): make fuzz FUZZ_SECONDS=3600
fuzz: $(addprefix $(FUZZ_DIR)/fuzz_,$(FUZZERS))
	$(call fuzz_each,fuzz_,$(FUZZERS),2200,$(FUZZ_SECONDS))

# Bounded run for CI (make test): a few seconds per fuzzer.
fuzz-link-ci: $(addprefix $(FUZZ_DIR)/fuzz_,$(FUZZERS))
	$(call fuzz_each,fuzz_,$(FUZZERS),2200,$(FUZZ_CI_SECONDS),ci)

bench-upload: host $(LINK_HARNESS_NATIVE) $(LINK_HARNESS_ARM)
	$(PY) tests/link/bench_upload.py --harness $(LINK_HARNESS_NATIVE) --arm $(LINK_HARNESS_ARM)

.PHONY: link-harness fuzz fuzz-link-ci bench-upload
