"""``pilco-lab bench learner|robot|service|safety|sweep|view``: each module measures one thing,
prints a table and writes it to ``data/bench/<what>.json`` and ``.md``."""
