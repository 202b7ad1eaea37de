"""HIL rig: a simulated free-floating plant playing the CAN drives and the vision system against the firmware."""
