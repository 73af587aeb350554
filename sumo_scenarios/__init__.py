"""SUMO scenario files and a small API that locates and builds them."""
