"""sim_bridge: a PeopleBot-like 2D simulator on pymunk standing in for MobileSim."""
