"""The application layer: settings, the pose service (memory + solver pool), the registry.

REST (and gRPC) are thin adapters over :class:`graspose.app.service.PoseService`.
"""
