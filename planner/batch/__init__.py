"""Batch planning of many tasks under many criteria, locally or on a Dask cluster."""
