# plant.mk - HIL plant core (hil/plant): static library natively and for ARM, and its C unit test in C_TESTS.
PLANT_SRC := $(wildcard hil/plant/*.c)
PLANT_HDR := $(wildcard hil/plant/*.h)
NATIVE_LIBPLANT := $(NATIVE)/hil/plant/libhilplant.a
ARM_LIBPLANT := $(ARM)/hil/plant/libhilplant.a

$(NATIVE)/hil/plant/%.o: hil/plant/%.c $(PLANT_HDR) $(SHARED_HDR)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -Ishared -Ihil/plant -c $< -o $@

$(ARM)/hil/plant/%.o: hil/plant/%.c $(PLANT_HDR) $(SHARED_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_CFLAGS) -Ishared -Ihil/plant -c $< -o $@

$(NATIVE_LIBPLANT): $(patsubst hil/plant/%.c,$(NATIVE)/hil/plant/%.o,$(PLANT_SRC))
	rm -f $@ && ar rcs $@ $^

$(ARM_LIBPLANT): $(patsubst hil/plant/%.c,$(ARM)/hil/plant/%.o,$(PLANT_SRC))
	rm -f $@ && $(CROSS_COMPILE)ar rcs $@ $^

$(eval $(call c_test,test_hil_plant,tests/hil/test_plant.c tests/ctest.h,-Ishared -Ihil/plant -Itests,\
  hil/plant/libhilplant.a libffd.a))
$(eval $(call c_test,test_hil_drive,tests/hil/test_drive.c tests/ctest.h,-Ishared -Ihil/plant -Itests,\
  hil/plant/libhilplant.a libffd.a))

# The firmware's bus-less unit tests and its benchmark fly against these drives and this plant
# (tests/firmware/fw_sim.h; they link libhilplant.a, firmware/firmware.mk): rebuilt when a header changes.
$(addprefix $(NATIVE)/tests/,$(FW_TESTS)) $(addprefix $(ARM)/tests/,$(FW_TESTS)) $(FW_BENCH_NATIVE) $(FW_BENCH_ARM): \
  $(PLANT_HDR)
