"""Convex, physically consistent identification of inertial, friction and armature parameters.

After Lee, Wensing & Park (2020), "Geometric robot dynamic identification: a convex
programming approach", with Coulomb and viscous friction and armature. The pipeline is
`identify.identify(logs, robot, options)`; its pieces, one concern each:

- `options`: IdentifyOptions and FilterSpec (checked before any work), and the `[identify]`
  section of mboreplay's configuration, which it registers;
- `filtering`: zero-phase filtering and differentiation, resampling, decimation;
- `regressor`: the per-joint stacked regressor (pinocchio + armature + friction), its QR
  reduction, rank and condition number;
- `inertia`: conversions between φ (pinocchio's order), the pseudo-inertia J, URDF
  inertials and other parameter orders; `consistency`: J ⪰ 0 checks and repairs;
  `ellipsoids`: bounding ellipsoids from URDF geometry;
- `programs`: ols, lmi, euclidean and geometric, their verification and the γ rule;
- `validation`: torque RMSE/NRMSE per joint; `urdf_out`: a URDF with identified inertials;
- `excitation` and `synthetic`: test data with known truth (the parameter file, `Params`,
  is `mboreplay.params`);
- `blas`: a single-thread BLAS limit for the many small factorisations.
"""
