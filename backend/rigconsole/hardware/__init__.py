"""Device contracts, real serial drivers and the factory that builds the configured rig."""
