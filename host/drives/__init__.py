"""Drive commissioning over python-canopen: scan a bus, check drives against DCF/EDS and firmware config."""
