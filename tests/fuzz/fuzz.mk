# fuzz.mk - libFuzzer targets of the firmware's parsers (config, vision) and the store's crash-state test.
FW_FUZZERS      := $(patsubst tests/fuzz/fuzz_%.c,%,$(wildcard tests/fuzz/fuzz_*.c))
FW_FUZZ_SRC     := firmware/keys.c firmware/config.c firmware/vision.c $(wildcard shared/*.c)
TEST_EXTRA      += fuzz-fw-ci

# Objects from FUZZ_DIR/obj (shared/link/link.mk: FUZZ_CFLAGS and its rule).
$(FUZZ_DIR)/fw_fuzz_%: $(FUZZ_DIR)/obj/tests/fuzz/fuzz_%.o $(patsubst %.c,$(FUZZ_DIR)/obj/%.o,$(FW_FUZZ_SRC))
	$(FUZZ_CC) $(FUZZ_CFLAGS) $^ -lm -o $@

# Long run: make fuzz-fw FUZZ_SECONDS=3600 (figures in docs/firmware.md, "Tests").
fuzz-fw: $(addprefix $(FUZZ_DIR)/fw_fuzz_,$(FW_FUZZERS))
	$(call fuzz_each,fw_fuzz_,$(FW_FUZZERS),4096,$(FUZZ_SECONDS))

fuzz-fw-ci: $(addprefix $(FUZZ_DIR)/fw_fuzz_,$(FW_FUZZERS))
	$(call fuzz_each,fw_fuzz_,$(FW_FUZZERS),4096,$(FUZZ_CI_SECONDS),ci)

.PHONY: fuzz-fw fuzz-fw-ci

# Crash consistency of the trajectory store: every crash state of its recorded calls (C test, native and ARM).
$(eval $(call c_test,test_store_crash,tests/fuzz/test_store_crash.c,-Ifirmware -Itests,firmware/store.o))
