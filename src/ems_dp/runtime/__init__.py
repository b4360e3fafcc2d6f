"""What runs on the vehicle, without ROS: the planner core (routes, SOC and demands in, plans and
set-points out), the execution of each step at the driver's demand, how far a prediction is trusted,
the simulated powertrain core, and the two together in one process (closed_loop). The ROS nodes are
thin wrappers of these cores."""
