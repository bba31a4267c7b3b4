"""Generated gRPC stubs of proto/graspose/v1 (scripts/gen_proto.py): do not edit."""
