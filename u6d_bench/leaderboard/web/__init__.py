"""The web application: the factory (:mod:`.app`), its dependencies (:mod:`.deps`), the
routers (:mod:`.routes`), schemas, middlewares and helpers."""
