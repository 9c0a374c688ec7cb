# Fast DDS 2.9 interoperability (issue 11 item 6): qtraj-fastdds-client, a Fast DDS C++ client
# whose types fastddsgen generates from the unchanged idl/qtraj.idl at build time, against
# qtraj-server (Cyclone DDS) over loopback. Included by tests/CMakeLists.txt only when Fast DDS,
# Fast CDR and fastddsgen are found (Debian 12: libfastrtps-dev libfastcdr-dev fastddsgen).
set(gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(gen_sources ${gen}/qtraj.cxx ${gen}/qtrajPubSubTypes.cxx)
add_custom_command(OUTPUT ${gen_sources} ${gen}/qtraj.h ${gen}/qtrajPubSubTypes.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen}
  COMMAND ${QTRAJ_FASTDDSGEN} -replace -cs -d ${gen} ${QTRAJ_SOURCE_DIR}/idl/qtraj.idl
  DEPENDS ${QTRAJ_SOURCE_DIR}/idl/qtraj.idl
  COMMENT "fastddsgen: Fast DDS types from idl/qtraj.idl"
  VERBATIM)
# Generated code: not ours to keep warning-free (-w), compiled once into a library.
add_library(qtraj_fastdds_types STATIC ${gen_sources})
set_source_files_properties(${gen_sources} PROPERTIES COMPILE_OPTIONS -w)
target_include_directories(qtraj_fastdds_types PUBLIC ${gen})
target_link_libraries(qtraj_fastdds_types PUBLIC fastrtps fastcdr)

add_executable(qtraj-fastdds-client fastdds_client.cpp)
target_link_libraries(qtraj-fastdds-client PRIVATE qtraj_fastdds_types)

# Needs python3 (the trajectory comparison) like the contract test; well under a minute.
add_test(NAME dds_fastdds_interop
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/fastdds_interop_test.sh ${QTRAJ_SOURCE_DIR}
    $<TARGET_FILE:qtraj-fastdds-client> $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server>
    $<TARGET_FILE:qtraj-worker>)
set_tests_properties(dds_fastdds_interop PROPERTIES LABELS dds TIMEOUT 120)
