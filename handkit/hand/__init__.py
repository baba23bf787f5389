"""The hand model beside :mod:`handkit.skeleton`: kinematics (angles -> joints), surface shape
(capsules), gesture presets, and the palm frame / finger bend angles measured on 21 joints."""
