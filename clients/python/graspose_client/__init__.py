"""Typed Python client of the graspose service: REST and gRPC, sync and async.

>>> from graspose_client import RestClient, GrpcClient
>>> rest = RestClient("http://127.0.0.1:8080")
>>> rest.put_hand("hand-1", hand)                       # once
>>> answer = GrpcClient("127.0.0.1:50051").poses(       # after each grasp
...     {"hand_id": "hand-1", "object_ids": ["part"], "joint_angles": q, "torque_flags": f})

Every answer is a dictionary in the shape of the REST contract (``openapi.yaml``);
:func:`act_on` says whether a cell may act on it and :func:`summary` prints it plainly.
"""

from graspose_client.answers import ACT_PROBABILITY, act_on, summary
from graspose_client.errors import DeadlineExceededError, GrasposeClientError
from graspose_client.grpc_client import AsyncGrpcClient, GrpcClient, channel_credentials
from graspose_client.rest import AsyncRestClient, RestClient, mesh_object
from graspose_client.retry import NO_RETRY, RetryPolicy

__version__ = "0.1.0"

__all__ = [
    "ACT_PROBABILITY",
    "NO_RETRY",
    "AsyncGrpcClient",
    "AsyncRestClient",
    "DeadlineExceededError",
    "GrasposeClientError",
    "GrpcClient",
    "RestClient",
    "RetryPolicy",
    "__version__",
    "act_on",
    "channel_credentials",
    "mesh_object",
    "summary",
]
