// Device backend launches. See solver/non_rigid_device.h.
#include "solver/non_rigid_device.h"

namespace holocap::solver {

Status SolveNonRigidOnDevice(cl::ProgramRegistry&, const NonRigidProblem&, const BlockSparseStructure&,
                             const fusion::DeviceViews&, fusion::WarpField*, SolveReport*) {
  return InternalError("SolveNonRigidOnDevice: not written yet");
}

}  // namespace holocap::solver
