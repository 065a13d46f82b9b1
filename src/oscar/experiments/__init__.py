"""Experiment pipelines, reports and plots built on the training runs."""
