"""The JSON wire contract: the one conversion module between JSON and the domain.

REST, the CLI, the gRPC converter and the memory's stored form all read and write JSON-shaped
values here, so each rule is checked once, by the same code, with the same field names and
messages; REST's pydantic schemas only document the shape (``openapi.yaml``).  The core
(:mod:`graspose.core`) keeps no wire code.

- :mod:`.text`: JSON text to values (:func:`loads_strict`);
- :mod:`.fields`: required and unknown members, lists, member paths;
- :mod:`.models`: hands, objects, readings, options, priors, poses and contacts, both ways;
- :mod:`.meshes`: 3-D parts (mesh objects), their stable faces;
- :mod:`.requests`: the pose and simulation request bodies;
- :mod:`.cache`: hands and object models validated once per distinct content;
- :mod:`.results`: solve results, candidates and simulated grasps;
- :mod:`.calibration`: calibration and orientation bodies and results.
"""

from graspose.wire_json.cache import ParsedModels
from graspose.wire_json.calibration import (
    accumulator_from_dict,
    add_sample,
    calibrate_dict,
    calibration_request_from_dict,
    calibration_result_to_dict,
    calibration_settings_from_dict,
    fit_orientation_dict,
    orientation_request_from_dict,
    orientation_result_to_dict,
    sample_from_dict,
    wrench_truth_to_dict,
)
from graspose.wire_json.fields import (
    UNKNOWN_FIELD,
    check_fields,
    check_list,
    member_path,
    reject_unknown,
    required,
)
from graspose.wire_json.meshes import (
    MESH_OBJECT_FIELDS,
    Part,
    mesh_part_from_dict,
    mesh_part_to_dict,
    part_from_dict,
    registered_part_to_dict,
)
from graspose.wire_json.models import (
    FINGER_FIELDS,
    HAND_FIELDS,
    LINK_FIELDS,
    OBJECT_FIELDS,
    PALM_FIELDS,
    check_pose,
    contact_from_dict,
    contact_to_dict,
    finger_from_dict,
    hand_from_dict,
    hand_to_dict,
    object_from_dict,
    object_to_dict,
    options_from_dict,
    palm_from_dict,
    pose_to_dict,
    prior_from_dict,
    prior_to_dict,
    reading_from_dict,
    reading_to_dict,
    stats_to_dict,
)
from graspose.wire_json.requests import (
    MAX_OBJECTS,
    MAX_SECTIONS,
    REQUEST_FIELDS,
    SIMULATE_FIELDS,
    parse_pose_request,
    parse_simulate_request,
)
from graspose.wire_json.results import (
    advice_to_dict,
    candidate_to_dict,
    family_to_dict,
    grasp_to_dict,
    pose3d_to_dict,
    result_to_dict,
)
from graspose.wire_json.text import (
    NonFiniteNumberError,
    TooDeepError,
    json_error_reason,
    loads_strict,
)

__all__ = [
    "FINGER_FIELDS",
    "HAND_FIELDS",
    "LINK_FIELDS",
    "MAX_OBJECTS",
    "MAX_SECTIONS",
    "MESH_OBJECT_FIELDS",
    "OBJECT_FIELDS",
    "PALM_FIELDS",
    "REQUEST_FIELDS",
    "SIMULATE_FIELDS",
    "UNKNOWN_FIELD",
    "NonFiniteNumberError",
    "ParsedModels",
    "Part",
    "TooDeepError",
    "accumulator_from_dict",
    "add_sample",
    "advice_to_dict",
    "calibrate_dict",
    "calibration_request_from_dict",
    "calibration_result_to_dict",
    "calibration_settings_from_dict",
    "candidate_to_dict",
    "check_fields",
    "check_list",
    "check_pose",
    "contact_from_dict",
    "contact_to_dict",
    "family_to_dict",
    "finger_from_dict",
    "fit_orientation_dict",
    "grasp_to_dict",
    "hand_from_dict",
    "hand_to_dict",
    "json_error_reason",
    "loads_strict",
    "member_path",
    "mesh_part_from_dict",
    "mesh_part_to_dict",
    "object_from_dict",
    "object_to_dict",
    "options_from_dict",
    "orientation_request_from_dict",
    "orientation_result_to_dict",
    "palm_from_dict",
    "parse_pose_request",
    "parse_simulate_request",
    "part_from_dict",
    "pose3d_to_dict",
    "pose_to_dict",
    "prior_from_dict",
    "prior_to_dict",
    "reading_from_dict",
    "reading_to_dict",
    "registered_part_to_dict",
    "reject_unknown",
    "required",
    "result_to_dict",
    "sample_from_dict",
    "stats_to_dict",
    "wrench_truth_to_dict",
]
