# default: an alias of the takead preset (the main job).
extends: takead
