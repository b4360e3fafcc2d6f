"""ems_dp: predictive energy management of plug-in hybrids with lookup-table-based dynamic programming.

The numerical core (this package minus `ems_dp.ros`) imports no rclpy. Data flow and modules:
route -> power_demand -> tables -> shortest_path (LT-DP) / standard_dp -> setpoints -> forward_model
-> metrics.
"""

__version__ = "0.1.0"
