"""The plant and the controllers as long-lived processes: plant daemon, merging, launch, bridge."""
