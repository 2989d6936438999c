"""Learning controllers through the simulator: gradient policy learning (analytic gradients
through Warp rollouts with demonstration replay), the PPO baseline, evaluation and the
``diffwalk imitate`` command. Importing this package does no work."""
