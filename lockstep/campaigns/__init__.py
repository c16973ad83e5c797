"""Campaigns: many seeded flights from a campaign file, on a process pool or Dask.

``spec`` reads campaign files, ``flight`` flies one seed into one row, ``engines`` run
many, ``store`` keeps the results folder (resumable), ``tables`` aggregates, ``run``
ties them together (``python -m lockstep.campaign FILE``). docs/campaigns.md.
"""
