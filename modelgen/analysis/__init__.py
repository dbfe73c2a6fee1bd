"""Studies over many simulations: model accuracy, the controller comparison and the tuning."""
