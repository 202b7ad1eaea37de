"""run-on-vcan: a real SocketCAN vcan bus on any Linux host, directly or inside a tiny qemu guest."""
