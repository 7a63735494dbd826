"""``cowlift sweep``: :mod:`.config` (the sweep file), :mod:`.run` (the runs on the study's
engine) and :mod:`.report` (the table)."""
