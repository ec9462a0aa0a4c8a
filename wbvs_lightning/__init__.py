"""Self-supervised wide-baseline visual servoing via 3D equivariance."""
