"""Tuning: the paper's 8-step algorithm as data, and the automatic tuner that carries it out."""
