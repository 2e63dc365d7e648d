# Sourced by the closed-loop stages of scripts/{final_fit,survey_hold,view_input,view_input_dagger}.sh: the AVX2
# kernels the shipped model's selection record ran on (twin/cpu_kernels.py's AVX2_KERNELS, which tests/conftest.py
# and scripts/select_checkpoint.py pin; tests/scenarios/test_scripts_avx2_kernels.py keeps the two equal).
export OPENBLAS_CORETYPE=Haswell ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 DNNL_MAX_CPU_ISA=AVX2 \
    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL"
