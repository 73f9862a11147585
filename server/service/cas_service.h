// deltavol.v1.ContentStore on the callback API: uploads, resumable writes and reads of blobs.
// Handlers do only blob I/O (never geometry) and keep one write outstanding per stream.
#pragma once

#include "deltavol/v1/cas.grpc.pb.h"
#include "storage/blob_store.h"

namespace deltavol::server {

struct CasOptions {
  int64_t max_blob_bytes = 4LL << 30;  // larger digests are INVALID_ARGUMENT
  int64_t chunk_bytes = 1 << 20;       // Read chunk size
};

class CasService final : public v1::ContentStore::CallbackService {
 public:
  CasService(BlobStore* blobs, CasOptions options) : blobs_(blobs), options_(options) {}

  grpc::ServerUnaryReactor* FindMissing(grpc::CallbackServerContext* ctx,
                                        const v1::FindMissingRequest* request,
                                        v1::FindMissingResponse* response) override;
  grpc::ServerReadReactor<v1::WriteRequest>* Write(grpc::CallbackServerContext* ctx,
                                                   v1::WriteResponse* response) override;
  grpc::ServerUnaryReactor* QueryWriteStatus(grpc::CallbackServerContext* ctx,
                                             const v1::QueryWriteStatusRequest* request,
                                             v1::QueryWriteStatusResponse* response) override;
  grpc::ServerWriteReactor<v1::ReadResponse>* Read(grpc::CallbackServerContext* ctx,
                                                   const v1::ReadRequest* request) override;

 private:
  BlobStore* blobs_;
  CasOptions options_;
};

}  // namespace deltavol::server
