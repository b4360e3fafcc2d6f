"""The energy-management strategies: LT-DP (ltdp/: tables, their cache, the lattice shortest path and
the solver), the standard DP it is measured against, ECMS and the rule-based CD-CS, the operating
points of one step (step_points), the strategy registry and the plan check. Imports the vehicle and
the foundation."""
