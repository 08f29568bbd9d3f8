"""The learner: drains rollouts off the bus, trains, and broadcasts versioned weights."""
