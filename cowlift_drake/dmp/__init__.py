"""The DMP: :mod:`.primitive` (the joint-space DMP: basis, fit, rollout, save/load — one concept,
993 lines), :mod:`.demo` (a demonstration file: load, validate, save) and :mod:`.teaching`
(synthetic kinesthetic demonstrations)."""
