"""Pure numerics of ontime: robot, controller, profiles, fab map and the delay margin."""
