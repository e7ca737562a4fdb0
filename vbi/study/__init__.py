"""The study engine: labelled populations of crossings over the factors of a study file (bridge states,
temperatures, vehicles, speeds, road profiles, sensor noise levels), written to one Zarr (v3) store by tasks on
the execution layer (:mod:`vbi.execution`). Layout: docs/datasets.md.

:mod:`~vbi.study.schema` reads and validates a study file into a :class:`~vbi.study.schema.Study`, each factor
(:mod:`~vbi.study.factor`, listed in :mod:`~vbi.study.registry`) parsing its own levels; :mod:`~vbi.study.design`
gives its crossings (the full factorial or a seeded sample) and their labels; :mod:`~vbi.study.size` estimates
what it takes; :mod:`~vbi.study.store` makes, checks and reopens the store; :mod:`~vbi.study.task` is the block
task; :mod:`~vbi.study.run` runs the blocks not yet complete. :mod:`~vbi.study.campaign` is ``vbi campaign``'s
study over (road profile, speed), reduced to AF statistics instead of a store.

Each crossing is solved alone (one speed, one road seed, its own state's and vehicle's model, its own noise seed),
so the arrays do not depend on how the crossings are grouped or on the number of workers.
"""
