"""Stage 6: the 2D joints of every frame from the annotated keyframes (paper section 5).

Each frame borrows its upper-body joints (:data:`skeleton.UPPER_BODY`) from the upper-body
keyframe assigned to it and its lower-body joints from the lower-body one.  For one keyframe
``k`` and frame ``t`` (Sullivan & Carlsson, ECCV 2002, as the paper uses it):

1. *Alignment*: the similarity taking keyframe head and mid-feet onto the frame's
   (:func:`align_head_feet`); the keyframe's joints and edge elements move with it.
2. *Transfer*: each joint's neighbourhood of keyframe edge elements (within
   ``RADIUS * height``, Gaussian-weighted, weighted toward the links meeting at the joint and
   toward the joint's own body part) is matched to the frame's edge elements of the same colour
   region whose orientation differs by less than 45 degrees.  The joint's translation is the
   robust (Tukey-weighted, point-to-line) least-squares shift of those correspondences,
   re-matched a few times, started from their weighted median (:func:`estimate_translations`).
3. *Refinement*: normalised cross-correlation (``cv2.TM_CCOEFF_NORMED``) of the aligned keyframe
   patch around the joint in a small window of the frame (:func:`refine_ncc`), then the
   keyframe's apparent limb lengths, scaled by the alignment, are enforced within a tolerance,
   low-confidence joints moving most (:func:`enforce_limb_ratios`).
4. *Confidence* in [0, 1]: share of the neighbourhood matched, correlation score, agreement
   of transfer and refinement (:func:`joint_confidence`).

Beyond the paper, :func:`transfer` also transfers each part from the next nearest keyframe in
the part's distance matrix C, the one frames are assigned by (:data:`KEYFRAMES_PER_FRAME`, :func:`candidate_keyframes`) and
averages it in with weight ``exp(-(d - d_assigned) / beta)``: the click errors of two similar
keyframes are independent, so the mean halves their variance, which matters most for joints
nobody can see (marked by guess).  ``keyframes_per_frame=1`` is the paper exactly.

Missing joints.  ``joints_2d`` is NaN exactly where ``confidence`` is 0, and a joint is missing
when its (assigned) keyframe has no annotation for it (or the annotation lies outside the
keyframe image), when the keyframe is not annotated at all, when it lands outside the frame,
or when the analysis flagged the frame (decode failure, subject lost, no subject colour).
Other joints always get a finite position and a confidence > 0.

The matching uses one k-d tree per frame over (x, y, label) rather than
:func:`engine.edgels.match_edgels` (one tree per label per call), because the transfer
re-matches every joint's neighbourhood several times against the same frame.

All lengths are fractions of the subject's image height ``H`` (head centre to the midpoint of
the feet in the frame), so nothing depends on resolution or on a particular clip.


Modules: :mod:`.params`, :mod:`.model` (alignment, keyframe model), :mod:`.matching`,
:mod:`.appearance`, :mod:`.limbs` (limb ratios, confidence), :mod:`.frame` (one frame),
:mod:`.video` (the whole video, :func:`transfer`, :func:`propose`).
"""
from .params import (  # noqa: F401
    AGREE, CONVERGED, ICP_ITERATIONS, KEYFRAMES_PER_FRAME, LIMB_TOLERANCE, MATCH_DISTANCE,
    MAX_ANGLE_DEG, METHODS, MIN_HEIGHT_PX, NCC_ACCEPT, NCC_GAIN, NCC_TIE, OTHER_LINK_WEIGHT,
    OTHER_PART_WEIGHT, PATCH, PRIOR_MIN, RADIUS, SEARCH)
from .model import (  # noqa: F401
    KeyframeModel, align_head_feet, body_height, keyframe_model, nearest_link)
from .matching import (  # noqa: F401
    FrameEdgels, estimate_translations)
from .appearance import (  # noqa: F401
    refine_ncc)
from .limbs import (  # noqa: F401
    enforce_limb_ratios, joint_confidence)
from .frame import (  # noqa: F401
    transfer_frame, transfer_part)
from .video import (  # noqa: F401
    build_models, candidate_keyframes, propose, propose_arrays, transfer, transfer_arrays)
from ..geometry import apply_affine  # noqa: F401,E402
from ..skeleton import LOWER_BODY, UPPER_BODY  # noqa: F401,E402
