"""Build hook: setuptools compiles the cffi extension host._shared (host/_ffi_build.py) into the wheel."""

from setuptools import setup

setup(cffi_modules=["host/_ffi_build.py:ffibuilder"])
