"""The simulated partner: :mod:`.human` (the person who carries the lip's far end) and
:mod:`.scripted` (a scripted force profile)."""
