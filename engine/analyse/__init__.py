"""The analysis stage: from a video and its set-up marks to keyframes (paper section 4).

:func:`analyse` runs localisation (:func:`engine.localise.localise`), learns the colour regions
(:func:`engine.regions.learn_regions`), extracts every frame's directed edge elements
(:func:`engine.edgels.extract_edgels`), computes the distance matrices
(:func:`engine.distance.distance_matrices`), selects the upper- and lower-body keyframes
(:func:`engine.keyframes.select_keyframes`), lets each part draw on both parts' keyframes
(:func:`engine.keyframes.pool_keyframes`; or, with ``shared=True``, selects one set for both
parts together) and draws the pictures (:mod:`engine.pictures`).

Everything is cached in ``cache_dir`` (default ``<video>.keypose-cache/`` beside the video),
keyed by a hash of the inputs (the frames' content, :func:`engine.cachekey.content_key`, the set-up, a given
localisation), the parameters and the stage's source code, at two levels: *features* (localisation, regions, edge elements,
matrices A, B, C) and *selection* (D, keyframes, pictures; depends on alpha, T, beta too).  An
unchanged second run loads everything; a new alpha reuses the features; :func:`prune_cache`
keeps the folder bounded (one features set per video, its few most recent selections).  Pixels
are never cached, only features.  Matrices are ``.npy`` files opened memory-mapped, so a long video does
not need all eight N x N matrices in memory at once.

Frames that fail to decode, where the subject is lost, or where no subject region is found are
*flagged* (:data:`FLAG_NAMES`); they have no edge elements, never become keyframes and take the
keyframe of the nearest measured frame.  The stage goes on and says so in ``warnings``.


Modules: :mod:`.result` (:class:`Analysis`), :mod:`.cache` (keys, files, pruning),
:mod:`.driver` (:func:`analyse`).
"""
from .result import (  # noqa: F401
    Analysis, FLAG_NAMES, VERSION, localisation_from_points)
from .cache import (  # noqa: F401
    KEEP_SELECTIONS, default_cache_dir, load_analysis, prune_cache, save_analysis)
from .driver import (  # noqa: F401
    analyse, draw_pictures)
