"""Monte Carlo campaign: seeded runs of the firmware's control core against a plant that is not its model."""
