//! Host data ↔ burn tensors, and module weights written atomically.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

pub fn tensor1(v: Vec<f32>, dev: &Device) -> Tensor<1> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), dev)
}
pub fn tensor2(v: Vec<f32>, shape: [usize; 2], dev: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), dev)
}
pub fn tensor3(v: Vec<f32>, shape: [usize; 3], dev: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), dev)
}
/// All values of a tensor, row-major.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}

/// Save a module's parameters (burnpack) to `path` through a temporary file and a rename, so a
/// killed run never leaves a half-written file.
pub fn write_module_atomic<M: Module>(module: M, path: &Path) -> Result<(), String> {
    let bytes = module
        .into_record()
        .into_bytes()
        .map_err(|e| format!("cannot encode weights: {e:?}"))?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &bytes[..])
        .map_err(|e| format!("cannot write '{}': {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("cannot rename to '{}': {e}", path.display()))
}

/// Load parameters saved by [`write_module_atomic`] into `module` (which fixes the shapes); a
/// missing, corrupt or mis-shaped file is an error, not a panic.
pub fn read_module<M: Module>(module: M, path: &Path) -> Result<M, String> {
    if !path.is_file() {
        return Err(format!("'{}' does not exist", path.display()));
    }
    module
        .try_load_file(path)
        .map_err(|e| format!("'{}': {e:?}", path.display()))
}

/// True when every float parameter of the module is finite.
pub fn module_finite<M: Module>(module: &M) -> bool {
    struct Finite(bool);
    impl burn::module::ModuleVisitor for Finite {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.0 {
                self.0 = to_vec(param.val()).iter().all(|v| v.is_finite());
            }
        }
    }
    let mut v = Finite(true);
    module.visit(&mut v);
    v.0
}
