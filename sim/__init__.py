"""MuJoCo simulation layer of SoftMimicGen (imported as ``softmimicgen.sim``).

Robots, objects, controllers and tasks are separate pieces composed into a scene (dm_control style). The generator
talks to a task only through :class:`softmimicgen.sim.base.TaskEnv`. This package never imports the generator.
"""
