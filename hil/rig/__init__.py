"""The HIL rig: plan, fly every run (on vcan) against the plant, report (`python -m hil.rig`)."""
