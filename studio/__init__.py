"""The designer's studio: a web application in the browser over the gRPC RewardDesignService.

Installed as `ard_pp_studio`; `ard studio` starts it. It is a client of the service and never
imports JAX or `ard_pp`'s science: what is about rewards stays in the service, what is about
people (studies, participants, ratings, timings) is stored here.
"""
