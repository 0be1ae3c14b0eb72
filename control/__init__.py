"""Identification, references, the baseline law, the STFT classifier and the multi-modal scheme."""
