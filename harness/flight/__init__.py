"""Flying through the wire: one flight session (:mod:`.fly`, :mod:`.pairs`), the vehicles it
provisions, ground truth from the vehicles' own logs (:mod:`.truth`), flight logs
and the live view."""
