"""The numeric core (estimator/), its C kernels (estimator/_c) and the simulator (roadahead_sim/)."""
