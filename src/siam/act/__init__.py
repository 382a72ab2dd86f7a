"""Acting: the interaction prior and the grasp proposals a robot executes, from the pre frame alone."""

from siam.act.prior import Prior, PriorNetConfig, estimate_normals
from siam.act.propose import (
    DEFAULT_PRIOR_WEIGHTS,
    METHODS,
    Candidate,
    ProposeConfig,
    Proposer,
    ViewOpinion,
    rigid_faces,
)

__all__ = ["DEFAULT_PRIOR_WEIGHTS", "METHODS", "Candidate", "Prior", "PriorNetConfig", "ProposeConfig", "Proposer",
           "ViewOpinion", "estimate_normals", "rigid_faces"]
