"""Campaigns: many seeded flights from a campaign file, on a process pool or Dask.

``spec`` reads campaign files, ``flight`` flies one seed into one row, ``engines`` run
many, ``store`` keeps the results folder (resumable), ``tables`` and ``plots`` aggregate,
``run`` ties them together (``python -m lockstep.campaign FILE``), ``compare`` pairs two
campaigns' rows by seed. docs/campaigns.md.
"""
