"""Excitation, data sets with eq. 5 reconstruction, and the LSTM hysteresis estimators."""
