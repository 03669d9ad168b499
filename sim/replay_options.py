"""The replay's option vocabularies: the names ``navsvc replay`` offers as choices and their defaults.

Plain constants, no NumPy, OpenCV, rasterio or pymavlink, so that :mod:`sim.cli` builds its parser (``navsvc
--help``, ``navsvc replay --help``) without importing the simulator; the modules that use them import them from
here (and keep their old names: ``sim.replay.OUTPUTS``, ``sim.tlog_sequence.LOG_SUFFIXES``, ...).
"""

from __future__ import annotations

#: sequence formats of ``--format`` (:func:`sim.cli.detect_format`)
FORMATS = ("folder-csv", "ul14", "tlog")
#: position messages the daemon may send in a replay (:mod:`sim.replay`)
OUTPUTS = ("gps_input", "hil_gps", "odometry")
#: emulated flight stacks (:mod:`sim.replay`)
AUTOPILOTS = ("ardupilot", "px4")
#: synthetic flights' yaw behaviours (:mod:`sim.synthetic`)
YAW_MODES = ("along_track", "fixed", "steps")
#: flight log suffixes a tlog sequence reads (:mod:`sim.tlog_sequence`)
LOG_SUFFIXES = (".tlog", ".bin")
#: where a tlog sequence's truth comes from (:mod:`sim.tlog_sequence`)
POSITION_SOURCES = ("auto", "fused", "gnss")
#: time between UL14 frames, s (:mod:`sim.ul14_sequence`)
DEFAULT_FRAME_INTERVAL_S = 1.0
