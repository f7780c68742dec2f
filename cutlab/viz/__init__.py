"""Rerun recordings of trials: the rig in 3D, the signals as time series, the MPC's plans."""

from cutlab.viz.recording import TrialEntry, entry_for, trial_root, verify_recording, write_recording

__all__ = ["TrialEntry", "entry_for", "trial_root", "verify_recording", "write_recording"]
