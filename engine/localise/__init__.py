"""Subject localisation (paper section 4.1): head and feet in every frame.

Colour models of the head and of the feet are learnt from one set-up frame where the head
and both feet are marked.  In each frame the colours are back-projected, low-pass
filtered, and the fast radial symmetry transform (:mod:`engine.frst`) picks round and
elliptical blobs of the person's head and shoe scale as candidates.  The most temporally
consistent path through the candidates (a Viterbi trellis with a "missing" state and a
truncated-quadratic motion cost, method notes section 4) gives the head, and a second
trellis over ordered candidate pairs gives the left and right foot, their identity carried
by continuity from the set-up frame.  A bounding box follows from the head, the feet and
body proportions.

Every length is a fraction of the person's image height ``H`` (px), first estimated from
the set-up marks and then followed from frame to frame, so nothing depends on a clip's
resolution or on how far the camera is.

Stages: :func:`learn_head_feet` (set-up frame), :func:`detect_candidates` (one frame),
:func:`track` (the whole sequence), and :func:`localise` streaming over a frame source.


Modules: :mod:`.common` (parameters, data classes), :mod:`.colour`, :mod:`.candidates`,
:mod:`.tracking`, :mod:`.video` (streaming, cache).
"""
from .common import (  # noqa: F401
    DAMPING, FEET_BELOW_HEAD, FOLLOW_SCORE, FOOT_RADIUS, FOOT_RADIUS_WORK, FrameCandidates,
    HEAD_RADIUS, HEAD_TO_FEET, HeadFeetModel, LOST_GRACE, Localisation, MAX_FOOT_SPREAD, MISS_SCORE,
    N_CANDIDATES, RADIUS_SPREAD, SIGMA_FOOT, SIGMA_HEAD, TAU, VELOCITY_MEMORY, VERSION)
from .colour import (  # noqa: F401
    estimate_height, learn_head_feet)
from .candidates import (  # noqa: F401
    detect_candidates)
from .tracking import (  # noqa: F401
    body_box, track)
from .video import (  # noqa: F401
    load_localisation, localise, save_localisation)
from .video import _Follower  # noqa: F401,E402  (tests drive it directly)
