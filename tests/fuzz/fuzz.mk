# fuzz.mk - libFuzzer targets of the firmware's parsers (config, vision) and the store's crash-state test.
FW_FUZZERS      := $(patsubst tests/fuzz/fuzz_%.c,%,$(wildcard tests/fuzz/fuzz_*.c))
FW_FUZZ_SRC     := firmware/keys.c firmware/config.c firmware/vision.c $(wildcard shared/*.c)
TEST_EXTRA      += fuzz-fw-ci

# Objects from FUZZ_DIR/obj (shared/link/link.mk: FUZZ_CFLAGS and its rule).
$(FUZZ_DIR)/fw_fuzz_%: $(FUZZ_DIR)/obj/tests/fuzz/fuzz_%.o $(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(FW_FUZZ_SRC))
	$(FUZZ_CC) $(FUZZ_CFLAGS) $^ -lm -o $@

# Long run: make fuzz-fw FUZZ_SECONDS=3600 (figures in docs/firmware.md, "Tests").
fuzz-fw: $(addprefix $(FUZZ_DIR)/fw_fuzz_,$(FW_FUZZERS))
	@set -e; for f in $(FW_FUZZERS); do mkdir -p $(FUZZ_DIR)/corpus-fw-$$f; \
	  echo "== fw_fuzz_$$f $(FUZZ_SECONDS) s"; \
	  $(FUZZ_DIR)/fw_fuzz_$$f -max_total_time=$(FUZZ_SECONDS) -max_len=4096 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/crash-fw-$$f- $(FUZZ_DIR)/corpus-fw-$$f; done

fuzz-fw-ci: $(addprefix $(FUZZ_DIR)/fw_fuzz_,$(FW_FUZZERS))
	@set -e; for f in $(FW_FUZZERS); do mkdir -p $(FUZZ_DIR)/corpus-fw-$$f; \
	  echo "== fw_fuzz_$$f $(FUZZ_CI_SECONDS) s (CI)"; \
	  $(FUZZ_DIR)/fw_fuzz_$$f -max_total_time=$(FUZZ_CI_SECONDS) -max_len=4096 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/crash-fw-$$f- $(FUZZ_DIR)/corpus-fw-$$f >$(FUZZ_DIR)/ci-fw-$$f.log 2>&1 \
	    || { tail -n 40 $(FUZZ_DIR)/ci-fw-$$f.log; exit 1; }; tail -n 3 $(FUZZ_DIR)/ci-fw-$$f.log; done

.PHONY: fuzz-fw fuzz-fw-ci

# Crash consistency of the trajectory store: every crash state of its recorded calls (C test, native and ARM).
$(eval $(call c_test,test_store_crash,tests/fuzz/test_store_crash.c,-Ifirmware -Itests,firmware/store.o))
