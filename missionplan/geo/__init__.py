"""Importers for real searches (issue 16): the files a search team has -> contract scenarios.

- :mod:`.sources`: GeoJSON (CalTopo/SARTopo, OSM overpass/JOSM), KML/KMZ, QGC ``.plan``, GPX and
  typed ``LAT,LON[,R]`` -> features;
- :mod:`.area`: the search area's polygon and the grid (origin, cells, mask) over it;
- :mod:`.obstacles`: OSM building footprints with heights, no-fly zones with floor and ceiling;
- :mod:`.launch`: launch and landing points, snapped to distinct flyable cells;
- :mod:`.prior`: segments with POA, the ring model, a GeoTIFF, uniform, mixed by weight;
- :mod:`.importer`: ``missionplan import`` itself (staged, checked, then written);
- :mod:`.values`: lengths, distances, durations and POA values as people type them.

This layer sits between the exporter and the command line: it uses core, world (geodesy, the
vectorised footprints) and export (the timing model behind ``--endurance``), never planning.
"""
