# hil.mk - `make hil`: plan, fly every HIL run (vcan directly or in the run-on-vcan guest), report; run last by `make test`.
HIL_OUT := $(BUILD)/hil

.PHONY: hil hil-report

# One command: host plan natively, then one run-on-vcan invocation (at most one guest boot) for all
# runs, then the report (build/hil/report.json, build/hil/paths.png); fails unless every criterion holds.
hil: host firmware
	$(PY) -m hil.rig all --out $(HIL_OUT)

# Recompute the report from the last flights without flying again.
hil-report: host
	$(PY) -m hil.rig report --out $(HIL_OUT)

HIL_TEST := hil
