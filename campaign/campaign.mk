# campaign.mk - the Monte Carlo campaign (campaign/): the plant's truth tests, the native driver, `make campaign`, its bench and CI check.
# (campaign/ sorts before firmware/ and hil/: their libraries are named by path, their variables are not set yet.)
$(eval $(call c_test,test_mismatch,tests/campaign/test_mismatch.c,-Ishared -Ihil/plant -Itests,hil/plant/libhilplant.a libffd.a))

# The native driver: the firmware's own core (libfw.a, unchanged) against the plant and its drives.
CAMPAIGN_BIN := $(NATIVE)/campaign/campaign-run
CAMPAIGN_SRC := campaign/run.c campaign/main.c
CAMPAIGN_LIBS := $(NATIVE)/firmware/libfw.a $(NATIVE)/hil/plant/libhilplant.a $(NATIVE)/libffd.a

$(eval $(call c_objs,$(NATIVE),$(CC) $(NATIVE_CFLAGS) -Ishared -Ifirmware -Ihil/plant -Icampaign,campaign,campaign))

$(CAMPAIGN_BIN): $(patsubst campaign/%.c,$(NATIVE)/campaign/%.o,$(CAMPAIGN_SRC)) $(CAMPAIGN_LIBS)
	$(CC) $(filter %.o,$^) $(CAMPAIGN_LIBS) $(LDLIBS) -pthread -o $@

# `make campaign`: CAMPAIGN_RUNS seeded runs (default 1000) of CAMPAIGN_SCENARIO's planned trajectory on every
# core -> build/campaign/report.json and figures; `make campaign SEED=k` replays seed k with its plots.
# CAMPAIGN_ARGS passes more options (e.g. --without vision-bias, --set mass_rel=0.1).
CAMPAIGN_RUNS ?= 1000
CAMPAIGN_SCENARIO ?= scenarios/paper.toml
CAMPAIGN_ARGS ?=
.PHONY: campaign bench-campaign campaign-ci

campaign: host $(CAMPAIGN_BIN)
ifdef SEED
	$(PY) -m campaign replay --scenario $(CAMPAIGN_SCENARIO) --seed $(SEED) $(CAMPAIGN_ARGS)
else
	$(PY) -m campaign run --scenario $(CAMPAIGN_SCENARIO) --runs $(CAMPAIGN_RUNS) $(CAMPAIGN_ARGS)
endif

# Runs per second of the whole campaign pipeline (planning excluded) on every core.
BENCHES += bench-campaign
bench-campaign: host $(CAMPAIGN_BIN)
	@echo "== bench-campaign: seeded mismatch runs of scenarios/paper.toml"
	@$(PY) -m campaign bench --runs 100 --out $(BUILD)/campaign-bench

# CI: a small campaign in the board's firmware configuration and one in the HIL rig's (--rig: its control rate
# and joint gains), and a check of each report (counts and simulated time only, no wall-clock bound).
CAMPAIGN_CI_RUNS ?= 50
# Seeds 0-49 end within target 48 times in the board's configuration and 47 times in the rig's with the tracker of
# docs/campaign.md (46 and 38 before the drift observer and the decoupled damping); the runs are a function of the
# seeds, so the bounds leave room for floating-point differences between machines only.
CAMPAIGN_CI_MIN_WITHIN ?= 46
CAMPAIGN_CI_RIG_MIN_WITHIN ?= 45
TEST_EXTRA += campaign-ci
campaign-ci: host $(CAMPAIGN_BIN)
	$(PY) -m campaign run --runs $(CAMPAIGN_CI_RUNS) --out $(BUILD)/campaign-ci --quiet --no-figures
	$(PY) -m campaign check $(BUILD)/campaign-ci/report.json --runs $(CAMPAIGN_CI_RUNS) --max-collisions 0 \
	  --min-within $(CAMPAIGN_CI_MIN_WITHIN)
	$(PY) -m campaign run --rig --runs $(CAMPAIGN_CI_RUNS) --out $(BUILD)/campaign-ci-rig --quiet --no-figures
	$(PY) -m campaign check $(BUILD)/campaign-ci-rig/report.json --runs $(CAMPAIGN_CI_RUNS) --max-collisions 0 \
	  --min-within $(CAMPAIGN_CI_RIG_MIN_WITHIN)

# The Python tests drive the native driver (tests/campaign).
test-py: $(CAMPAIGN_BIN)
