"""Trial logs: one trial per MCAP file (profile ``ros2``, CDR-encoded ROS 2 messages).

See ``cutlab.logs.topics`` for the canonical topics, ``cutlab.logs.trial_mcap`` for the mapping of
a :class:`~cutlab.trial.TrialLog` onto them, ``cutlab.logs.mcap_write`` and ``cutlab.logs.mcap_read``
for the file layout.
"""

from cutlab.logs.trial_mcap import read_info, read_log, read_metadata, read_trial, write_log, write_trial

__all__ = ["read_info", "read_log", "read_metadata", "read_trial", "write_log", "write_trial"]
