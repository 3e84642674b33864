"""One module per task; each registers itself with ``softmimicgen.sim.registry.register_task``."""
