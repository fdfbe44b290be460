"""Input and output of plans: destinations, the HDF5 plan file, reports and figures."""
