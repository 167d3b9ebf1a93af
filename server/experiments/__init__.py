"""What the offline experiments (``pilco-lab reproduce``, ``pilco-lab sweep``) share: running
many independent jobs, each in a fresh process, on this machine or on a Ray cluster, with the
command's own process storing every result as it comes back (``executor``); and the statistics
of results over seeds (``stats``)."""
