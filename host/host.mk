# host.mk - builds the cffi extension host._shared (shared C math and host C helpers) into the venv's package.
HOST_EXT_DEPS := host/_ffi_build.py $(wildcard shared/*.[ch]) $(wildcard host/chelper/*.[ch]) \
                 $(wildcard shared/link/*.[ch]) $(wildcard firmware/*.[ch]) $(wildcard hil/plant/*.[ch])
HOST_EXT_STAMP := $(BUILD)/cffi/.stamp

host: $(HOST_EXT_STAMP)

$(HOST_EXT_STAMP): $(HOST_EXT_DEPS)
	@mkdir -p $(@D)
	$(PY) host/_ffi_build.py
	@touch $@
