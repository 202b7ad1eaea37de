# plan.mk - the planner's make targets: `demo` (the README's main job: plan the paper scenario) and bench-plan.
PAPER_SCENARIO := scenarios/paper.toml
BENCHES        += bench-plan

.PHONY: demo bench-plan

# Plans the paper scenario, writes the CSV and the figures, prints the summary.
demo: host
	@mkdir -p $(BUILD)
	$(VENV)/bin/host plan $(PAPER_SCENARIO) -o $(BUILD)/paper_traj.csv --plot $(BUILD)/paper_plan.png

# Planning time in-process and from a cold CLI start, time per RK4 step.
bench-plan: host
	$(PY) -m host.plan.bench
