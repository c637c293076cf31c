"""Pure numerics of ontime: the robot, its controller, profiles, the fab map and the delay margin."""
