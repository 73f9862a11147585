# Python stubs of proto/deltavol/v1 for client/python/deltavol_client.py, generated at build time
# with protoc --python_out and grpc_python_plugin into ${CMAKE_CURRENT_BINARY_DIR}/gen.
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
set(py_out ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(py_files)
foreach(name cas settings jobs)
  list(APPEND py_files ${py_out}/deltavol/v1/${name}_pb2.py ${py_out}/deltavol/v1/${name}_pb2_grpc.py)
endforeach()
add_custom_command(
  OUTPUT ${py_files}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${py_out}
  COMMAND protobuf::protoc -I ${PROJECT_SOURCE_DIR}/proto --python_out=${py_out}
          --grpc_python_out=${py_out} --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN}
          deltavol/v1/cas.proto deltavol/v1/settings.proto deltavol/v1/jobs.proto
  DEPENDS ${PROJECT_SOURCE_DIR}/proto/deltavol/v1/cas.proto
          ${PROJECT_SOURCE_DIR}/proto/deltavol/v1/settings.proto
          ${PROJECT_SOURCE_DIR}/proto/deltavol/v1/jobs.proto
  COMMENT "Generating Python stubs of deltavol.v1")
add_custom_target(deltavol_python_stubs ALL DEPENDS ${py_files})
set(DELTAVOL_PY_STUBS ${py_out} PARENT_SCOPE)
