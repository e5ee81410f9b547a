"""The coordinator: scenarios, the pure planning core, and the coordinator process."""
