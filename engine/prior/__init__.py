"""A pose prior learned from motion capture (``make prior``), and its use by the 3D lift.

Modules: :mod:`.bvh` and :mod:`.deepmimic` read training files into the 15 canonical joints,
:mod:`.features` turns joints into rotation-free link directions, :mod:`.model` is the fitted
density (Gaussian / PPCA / mixture) with its residual and Jacobian, :mod:`.build` is the
build step that reads ``../shared/data/prior`` and writes :data:`.model.DEFAULT_PATH`.
"""
