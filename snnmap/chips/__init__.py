"""One module per real chip: what its target data cannot say (vendor simulators, configurations)."""
