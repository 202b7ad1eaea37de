# tests.mk - C unit tests of shared/: each tests/shared/test_NAME.c is one program, built natively and for ARM.
SHARED_TESTS := $(patsubst tests/shared/%.c,%,$(wildcard tests/shared/test_*.c))
$(foreach t,$(SHARED_TESTS),$(eval $(call c_test,$(t),tests/shared/$(t).c,-Ishared -Itests,libffd.a)))

# Benchmark: one RK4 step natively in C and through the cffi binding, measured in one run.
BENCHES += bench-shared
$(eval $(call c_prog,bench/bench_rk4,tests/bench/bench_rk4.c,-Ishared,libffd.a))

.PHONY: bench-shared
bench-shared: $(NATIVE)/bench/bench_rk4 host
	@echo "== bench-shared: RK4 step of eq. (4)"
	@c_us=$$($(NATIVE)/bench/bench_rk4 | tee /dev/stderr | awk '/rk4_step_c_us/ {print $$2}'); \
	  $(PY) tests/bench/bench_binding.py $$c_us
