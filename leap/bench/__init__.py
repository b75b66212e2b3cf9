"""``leap-bench``: throughput benchmarks of leap's operations and the mesh-BVH baselines."""
