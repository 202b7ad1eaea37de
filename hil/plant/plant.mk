# plant.mk - HIL plant core (hil/plant): static library natively and for ARM, and its C unit tests in C_TESTS.
$(eval $(call c_lib,hil/plant,hil/plant,hil/plant/libhilplant.a,$(wildcard hil/plant/*.c),-Ishared -Ifirmware -Ihil/plant))

$(eval $(call c_test,test_hil_plant,tests/hil/test_plant.c,-Ishared -Ihil/plant -Itests,hil/plant/libhilplant.a libffd.a))
$(eval $(call c_test,test_hil_drive,tests/hil/test_drive.c,-Ishared -Ihil/plant -Itests,hil/plant/libhilplant.a libffd.a))
