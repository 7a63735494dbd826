"""XDF recordings as labs get them: :mod:`.reader` (streams, clocks, markers → recordings) and
:mod:`.chunks` (the file's chunk walk: truncation, footers)."""
