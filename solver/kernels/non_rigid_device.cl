// Placeholder: filled in by the device backend.
__kernel void nr_placeholder(__global float* x) { x[get_global_id(0)] = 0.0f; }
