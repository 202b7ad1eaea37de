# drives.mk - `make drives-vcan`: host drives and the third-party (python-canopen) drive drill on a real vcan bus.
.PHONY: drives-vcan
drives-vcan: host $(NATIVE)/firmware/ovf-fw
	$(PY) -m pytest -m hil -p no:cacheprovider tests/drives/test_drives_vcan.py
TEST_GUEST += drives-vcan
