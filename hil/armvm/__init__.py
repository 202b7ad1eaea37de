"""The optional ARM kernel guest (make hil-armvm): the firmware on an armhf kernel under qemu-system-arm."""
