"""Flight recordings for Rerun's viewer: the simulated-time recorder (:mod:`.sim`), the
read-back used by tests and reports (:mod:`.readback`) and ``codrone view`` (:mod:`.view`).
The entities are those of :mod:`companion.recording`. Needs the ``viewer`` extra."""
