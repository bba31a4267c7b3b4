"""The gRPC interface (package ``graspose.v1``): thin servicers over the application layer."""

from graspose.grpc.server import attach_to_app, create_server

__all__ = ["attach_to_app", "create_server"]
