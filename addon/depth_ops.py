"""Depth flags proposed by the pose prior, for the person to check (issue 12).

``keypose.propose_depth`` fills every flag the person has not set on the current keyframe
(or on every fully marked keyframe) with the prior's proposal and its probability
(:func:`engine.prior.propose.propose_keyframes`); flags the person set are kept and condition
the others.  A keyframe entry remembers per link whether its flag was proposed
(``KEYPOSE_PG_keyframe.proposed``) and with what probability; toggling a link marks it set.
The panel marks proposed flags below :data:`engine.prior.propose.DOUBTFUL` for the person.
"""
from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty

from . import jobs, tracks
from ..engine.skeleton import L
from .opsupport import _need_keyframes, current_frame, settings_of


def _lengths(s):
    """The person's lengths if given, else None: estimated from the keyframes' clicks."""
    return np.array(s.limb_lengths, float) if s.use_custom_lengths else None


def given_flags(item) -> np.ndarray:
    """(L,) int8: the flags the person set on a keyframe entry (0 where unset or proposed)."""
    depth = np.array(item.depth, np.int8)
    return np.where(np.array(item.proposed, bool), 0, depth).astype(np.int8)


def doubtful_links(item) -> list:
    """Link indices whose flag is proposed with a probability below the doubt threshold."""
    from ..engine.prior.propose import DOUBTFUL
    return [k for k in range(L) if item.proposed[k] and item.probability[k] < DOUBTFUL]


def mark_set(item, link: int) -> None:
    """The person chose this link's flag: it is no longer the prior's proposal."""
    proposed = list(item.proposed)
    proposed[link] = False
    item.proposed = proposed


class KEYPOSE_OT_propose_depth(bpy.types.Operator):
    """Propose the depth flags not set yet from the pose prior; the doubtful ones are marked for you to set"""
    bl_idname = "keypose.propose_depth"
    bl_label = "Propose Depth Flags"
    bl_options = {'REGISTER', 'UNDO'}
    all_keyframes: BoolProperty(name="All keyframes", default=False,
                                description="Every keyframe with all joints marked, not only the current one")

    @classmethod
    def poll(cls, context):
        return _need_keyframes(cls, context)

    def execute(self, context):
        from ..engine.prior.propose import propose_keyframes
        s = settings_of(context)
        frame = current_frame(context)
        items = [it for it in s.keyframes if self.all_keyframes or it.frame == frame]
        try:
            joints = [tracks.joints_at(s.clip, it.frame) for it in items]
        except Exception as exc:  # the operator boundary: one line, never a traceback
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        ready = [k for k, x in enumerate(joints) if np.isfinite(x).all()]
        if not ready:
            self.report({'ERROR'}, "mark every joint of the keyframe first" if not self.all_keyframes
                        else "no keyframe has every joint marked yet")
            return {'CANCELLED'}
        chosen = [items[k] for k in ready]
        given = np.stack([given_flags(it) for it in chosen])
        try:
            lengths = _lengths(s)
            if lengths is None:         # the person's proportions from every marked keyframe's clicks
                from ..engine.prior.propose import lengths_from_clicks
                marked = [tracks.joints_at(s.clip, it.frame) for it in s.keyframes]
                lengths = lengths_from_clicks(np.stack([m for m in marked if np.isfinite(m).all()]))
            flags, prob = propose_keyframes(np.stack([joints[k] for k in ready]), given, lengths)
        except Exception as exc:  # a missing or corrupt prior: named, the flags left as they were
            self.report({'ERROR'}, jobs.describe(exc))
            return {'CANCELLED'}
        doubtful = 0
        for it, f, p, g in zip(chosen, flags, prob, given):
            it.depth = [int(v) for v in f]
            it.proposed = [bool(v == 0) for v in g]
            it.probability = [float(v) for v in p]
            doubtful += len(doubtful_links(it))
        self.report({'INFO'}, f"proposed depth flags on {len(chosen)} keyframe(s); {doubtful} doubtful "
                    "(marked): set those")
        return {'FINISHED'}


CLASSES = (KEYPOSE_OT_propose_depth,)
