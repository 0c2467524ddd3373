"""The road layer under the scenarios, perception and the expert: routes over highway-env's road
network with their navigation commands (:mod:`.route`), and traffic regulation — lights, stop
lines, the vehicles that obey them (:mod:`.traffic`)."""
