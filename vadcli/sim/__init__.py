"""Physics worlds (pymunk) that execute planned trajectories and report how closely they were followed."""
