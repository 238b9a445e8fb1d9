"""Playback and pictures of rollouts: the viser inspector, one state per browser client
(``inspector``, ``scene``), its standalone HTML export (``export``), MP4 videos rendered
headless (``rendering``) and the 3-D projections of features it shows (``projections``).

Nothing here touches the database or the job queue: :mod:`app.services.viewer` decides
which rollout the inspector shows, and the evaluate job's runner writes the files.
"""
