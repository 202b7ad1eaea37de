# hil.mk - `make hil`: plan, fly every HIL run (vcan directly or in the run-on-vcan guest), report; run last by `make test`.
HIL_OUT := $(BUILD)/hil

.PHONY: hil hil-report hil-busy

# One command: host plan natively, then one run-on-vcan invocation (at most one guest boot) for all
# runs, then the report (build/hil/report.json, build/hil/paths.png); fails unless every criterion holds.
hil: host firmware
	$(PY) -m hil.rig all --out $(HIL_OUT)

# Recompute the report from the last flights without flying again.
hil-report: host
	$(PY) -m hil.rig report --out $(HIL_OUT)

# The machine-load check of CI (.ci/run, after `make test`): the lockstep runs most exposed to load
# (the link run, uploading and fetching its log over the pty; a feed-forward-off run; the heartbeat
# and vision drills, whose timeouts count nominal time) flown again beside two CPU-hog processes;
# each must log byte for byte what the idle `make hil` logged in $(HIL_OUT) and get the same verdict.
# The hogs' bound (2 h) is above the rig's own budget for these runs (docs/hil.md): a slow machine
# gets a slow pass; a hung run is ended by the rig.
HIL_BUSY_RUNS := nominal-1,ff-off-1,drill-heartbeat-stop,drill-vision-freeze
hil-busy: host firmware
	$(PY) -m hil.hogs 2 --timeout 7200 -- \
	  $(PY) -m hil.rig all --out $(BUILD)/hil-busy --only $(HIL_BUSY_RUNS) --compare $(HIL_OUT)

HIL_TEST := hil
