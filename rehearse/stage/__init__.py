"""Group motion on the 2D stage: formations, matching, paths, rules, plan, feasibility.

Conventions used everywhere in this package
-------------------------------------------
* Positions are metres on the stage floor.  The origin is centre stage on the
  front (downstage) edge; ``x`` grows towards stage left (the dancers' left when
  they face the audience, house right), ``y`` grows upstage.  The stage is
  ``x in [-width/2, width/2]``, ``y in [0, depth]``; wings lie beyond ``|x| = width/2``.
* Facing and every other angle (arc ends, V direction, rotations) is a
  *bearing* in degrees seen from above: 0 = facing the audience (-y),
  90 = facing stage left (+x), 180 = facing upstage (+y), -90 = facing stage
  right (-x).  Positive angles turn the dancer to their own left (counter-
  clockwise seen from above).  The unit vector of bearing ``b`` is
  ``(sin b, -cos b)``; angles are reported in ``[-180, 180)``.
* Time is measures of the song; a segment's ``measures: [first, last]`` runs from
  the downbeat of ``first`` to the end of ``last`` (inclusive).
"""
