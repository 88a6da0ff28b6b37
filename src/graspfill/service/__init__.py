"""The distributed inference service (gRPC) and its client."""
