"""Demonstration generation: ego controllers, simulator backends, batches, importers."""
