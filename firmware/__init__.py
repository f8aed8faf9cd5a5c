"""polypod firmware: gait, contact ratio, controllers, the fixed-rate loop, telemetry
and the paper's probabilistic models. Imports only `boards` and the `hal` interfaces."""
