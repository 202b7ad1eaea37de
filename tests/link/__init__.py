"""Tests of the serial link (protocol, host upload over ptys, fault injection, power loss, bench)."""
