"""The thesis method (``--method thesis``): Porter (2012) chapter 3 as written, online and forward from the
init frame (:mod:`.tracking`: one small function per equation, and the thesis's ambiguities with what we
chose). Its init phase is the shared :func:`..init_phase.initialise`; nothing offline follows it."""
