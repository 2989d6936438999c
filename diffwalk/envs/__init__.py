"""Environments over the batched simulator: the imitation environment (differentiable or not)
and its Gymnasium vector-environment wrapper (:mod:`diffwalk.envs.vec_env`)."""
