"""The vehicle and its road: parameters and powertrain physics (model), the wheel demand of a drive
(demand), drives and routes (route), what a navigation system predicts of them (prediction), the
forward simulation of set-points (forward_model), fuel and energy metrics, and boundary checks of
inputs (validation). Imports only the foundation (errors, contract, config, maps, plan)."""
