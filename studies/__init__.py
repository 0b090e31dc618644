"""The experiment in its own vocabulary: study, protocol, participant, block, trial, condition."""
