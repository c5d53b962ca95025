# Multi-process integration tests: the test process is the orchestrator, the nodes are
# stmarray-node processes (loopback DDS, a domain id and discovery tag per test).
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(test_integration ${sources})
target_link_libraries(test_integration PRIVATE stmarray_dds stmarray_core GTest::gtest_main)
target_include_directories(test_integration PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(test_integration PRIVATE
                           STMARRAY_NODE_EXE="$<TARGET_FILE:stmarray-node>")
add_dependencies(test_integration stmarray-node)
gtest_discover_tests(test_integration DISCOVERY_TIMEOUT 60
                     PROPERTIES LABELS "integration;dds" TIMEOUT 120)
