# The DDS contract: qtraj.idl compiled by Cyclone's idlc into the C types and descriptors, plus
# the contract's other half every participant must agree on (topic names, QoS, RAII handles):
# qtraj_dds.hpp. One static library, so the generated code is compiled once.
idlc_generate(TARGET qtraj_idl_generated FILES ${CMAKE_CURRENT_SOURCE_DIR}/qtraj.idl
  WARNINGS no-implicit-extensibility)
add_library(qtraj_idl STATIC ${CMAKE_CURRENT_SOURCE_DIR}/qtraj_dds.cpp)
target_link_libraries(qtraj_idl PRIVATE qtraj_idl_generated)
target_link_libraries(qtraj_idl PUBLIC CycloneDDS::ddsc)
target_include_directories(qtraj_idl PUBLIC ${CMAKE_CURRENT_BINARY_DIR} ${QTRAJ_SOURCE_DIR})
target_compile_definitions(qtraj_idl PUBLIC QTRAJ_VERSION="${PROJECT_VERSION}")
