# plan.mk - the planner's make targets: `demo` (the README's main job: plan the paper scenario) and bench-plan.
PAPER_SCENARIO := scenarios/paper.toml
BENCHES        += bench-plan

.PHONY: demo bench-plan

# Plans the paper scenario, writes the CSV and the figures, prints the summary.
demo: host
	@mkdir -p $(BUILD)
	$(VENV)/bin/host plan $(PAPER_SCENARIO) -o $(BUILD)/paper_traj.csv --plot $(BUILD)/paper_plan.png

# Planning time in-process and from a cold CLI start, time per RK4 step; then every planner on the
# 200 generated scenarios of host/plan/generate.py (success rate, median and 95th-percentile time).
bench-plan: host
	$(PY) -m host.plan.bench

# C unit test of the planner core, natively and for ARM (qemu-arm) with the shared library.
$(eval $(call c_lib,host/chelper,host/chelper,host/chelper/libovf.a,$(wildcard host/chelper/*.c),-Ishared -Ihost/chelper))
$(eval $(call c_test,test_ovf,tests/host/test_ovf.c,-Ishared -Ihost/chelper -Itests,host/chelper/libovf.a libffd.a))
