"""Benchmarks of the offline simulator: tracking of the laws and the simulator's speed."""
