"""Host end of the serial link: framing over the shared C protocol, transport, client, CSV checks."""
