"""polypod firmware: gait, contact ratio, controllers, the fixed-rate loop, telemetry
and Model 2 of the paper (the `model` controller's). Imports only `boards` and the `hal` interfaces."""
