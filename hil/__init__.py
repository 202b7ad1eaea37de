"""HIL rig: a simulated free-floating plant that plays the CAN drives and the vision system."""
