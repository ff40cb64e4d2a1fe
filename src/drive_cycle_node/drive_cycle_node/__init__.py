"""Drive cycles, vehicle dynamics, gearbox, driver and dyno test profiles; publishes throttle and load."""
