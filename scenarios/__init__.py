"""The scenarios shipped with grc, installed as the package data ``grc.scenarios``.

``grc scenarios list`` shows them from any directory; ``grc run paper`` finds
``paper.yaml`` here when ``./scenarios`` has no file of that name.
"""
